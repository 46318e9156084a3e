"""Delay schedules and the history buffer."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dhp_torch.config import SEED_MAX, ConfigError
from dhp_torch.dynamics.delays import ConstantDelay, HistoryBuffer, RandomDelay, TimeVaryingDelay, build_delay


def test_constant_delay():
    d = ConstantDelay(3)
    assert d.bound == 3 and all(d(k) == 3 for k in range(50))


def test_random_delay_within_bounds_and_seeded():
    d = RandomDelay(a=1, b=5, seed=7)
    seq = d.sequence(2000)
    assert seq.min() == 1 and seq.max() == 5 and d.bound == 5
    counts = np.bincount(seq, minlength=6)[1:]
    assert (np.abs(counts / 2000 - 0.2) < 0.04).all()  # uniform on {1, …, 5}
    np.testing.assert_array_equal(RandomDelay(1, 5, seed=7).sequence(2000), seq)
    assert not np.array_equal(RandomDelay(1, 5, seed=8).sequence(2000), seq)
    # a later query that grows the table keeps the earlier draws
    d2 = RandomDelay(1, 5, seed=7)
    first = [d2(k) for k in range(10)]
    d2(5000)
    assert [d2(k) for k in range(10)] == first


def test_time_varying_delay_sweeps_its_range():
    d = TimeVaryingDelay(a=1, b=4, period=20)
    seq = d.sequence(40)
    assert d.bound == 4 and seq.min() == 1 and seq.max() == 4
    np.testing.assert_array_equal(seq[:20], seq[20:])  # periodic
    assert seq[0] == 1 + round(3 * 0.5) and seq[5] == 4  # sin(π/2) = 1 at k = period/4


def test_delay_in_time_units():
    d = build_delay(
        {"_target_": "dhp_torch.dynamics.delays.ConstantDelay", "tau": 0.1, "unit": "time"}, dt=0.05
    )
    assert d.tau == 2


def test_history_buffer_serves_delayed_states():
    phi = torch.tensor([[0.0], [-1.0], [-2.0]], dtype=torch.float64)  # x(0), x(−1), x(−2)
    buf = HistoryBuffer(phi)
    assert buf.size == 3
    assert buf.delayed(0).item() == 0.0 and buf.delayed(2).item() == -2.0
    for k in range(1, 6):
        buf.push(torch.tensor([[float(k)]], dtype=torch.float64))
        assert buf.current().item() == k
        for tau in range(3):
            assert buf.delayed(tau).item() == k - tau  # x(k − τ) including φ for k − τ < 0


def test_history_buffer_with_jumping_delay():
    """τ(k) jumping anywhere within [a, b] always gets x(k−τ(k)), never a stale state."""
    d = RandomDelay(a=1, b=4, seed=3)
    phi = torch.arange(0, -5, -1, dtype=torch.float64).reshape(5, 1)  # x(s) = s
    buf = HistoryBuffer(phi)
    taus = d.sequence(60)
    assert len(set(np.diff(taus))) > 3  # it really jumps
    for k in range(60):
        assert buf.delayed(int(taus[k])).item() == k - taus[k]
        buf.push(torch.tensor([[float(k + 1)]], dtype=torch.float64))


def test_history_buffer_batched():
    phi = torch.stack([torch.full((3, 2), float(i), dtype=torch.float64) for i in range(4)])
    buf = HistoryBuffer(phi)
    buf.push(torch.full((4, 2), 9.0, dtype=torch.float64))
    assert buf.delayed(0)[:, 0].tolist() == [9.0] * 4
    assert buf.delayed(1)[:, 0].tolist() == [0.0, 1.0, 2.0, 3.0]


def test_delay_in_time_units_must_be_whole_samples():
    d = build_delay(
        {"_target_": "dhp_torch.dynamics.delays.ConstantDelay", "tau": 0.15, "unit": "time"}, dt=0.05
    )
    assert d.tau == 3  # 0.15 / 0.05 = 2.9999999999999996 in floating point: still 3 samples
    with pytest.raises(ConfigError, match=r"2\.4 samples of plant\.dt=0\.05") as info:
        build_delay(
            {"_target_": "dhp_torch.dynamics.delays.RandomDelay", "a": 0, "b": 0.12, "unit": "time"}, dt=0.05
        )
    assert info.value.key == "delay.b"


@pytest.mark.parametrize(
    ("fields", "schedule"),
    [
        ({"tau": 3}, ConstantDelay),
        ({"a": 1, "b": 5, "seed": 2}, RandomDelay),
        ({"a": 1, "b": 4, "period": 10}, TimeVaryingDelay),
    ],
)
def test_delay_without_target_is_the_schedule_its_fields_name(fields, schedule):
    d = build_delay({**fields, "unit": "steps"})
    assert type(d) is schedule


@pytest.mark.parametrize("fields", [{"a": 1, "b": 5}, {}, {"tau": 2, "seed": 1}])
def test_delay_without_target_and_ambiguous_fields_is_an_error(fields):
    with pytest.raises(ConfigError, match="do not tell which schedule") as info:
        build_delay(fields, key="eval.delay")
    assert info.value.key == "eval.delay._target_"


def test_delay_target_must_be_a_schedule():
    with pytest.raises(
        ConfigError, match=r"must name a subclass of dhp_torch\.dynamics\.delays\.DelaySchedule"
    ):
        build_delay({"_target_": "dhp_torch.plants.DelayedLinearPlant"})


def test_delay_seed_range():
    assert RandomDelay(1, 5, seed=SEED_MAX).sequence(5).min() >= 1
    for bad in (-1, SEED_MAX + 1, 0.5):
        with pytest.raises(ConfigError) as info:
            RandomDelay(1, 5, seed=bad)
        assert info.value.key == "delay.seed"


def test_bound_key_names_the_field_that_sets_b():
    assert build_delay({"tau": 2}).bound_key == "delay.tau"
    assert build_delay({"a": 1, "b": 5, "seed": 0}, key="eval.delay").bound_key == "eval.delay.b"


def test_constant_delays_hold_each_delay_for_a_block():
    from dhp_torch.dynamics.delays import ConstantDelays

    d = build_delay({"_target_": "dhp_torch.dynamics.delays.ConstantDelays", "taus": [1, 4, 2], "block": 3})
    assert isinstance(d, ConstantDelays) and d.bound == 4
    assert d.sequence(10).tolist() == [1, 1, 1, 4, 4, 4, 2, 2, 2, 1]
    assert type(build_delay({"taus": [2, 3], "unit": "steps"})) is ConstantDelays  # inferred by its fields
    assert build_delay({"taus": [0.2, 0.4], "unit": "time"}, dt=0.1).taus == [2, 4]
    for bad in ({"taus": []}, {"taus": [1, -1]}, {"taus": 3}, {"taus": [1], "block": 0}):
        with pytest.raises(ConfigError, match=r"delay\.(taus|block)"):
            build_delay({"_target_": "dhp_torch.dynamics.delays.ConstantDelays", **bad})
