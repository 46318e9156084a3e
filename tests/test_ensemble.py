"""Seed ensembles: member j of ``ensemble=E`` is the run with seed ``seed + j``, in one batched process."""

from __future__ import annotations

import json

import pytest
import torch

from dhp_torch import train
from dhp_torch.models.networks import CriticNet, TanhNet
from dhp_torch.runs.checkpoint import load_networks

SMALL = [
    "model.samples=800",
    "model.iterations=10",
    "trainer.i_max=6",
    "trainer.states=256",
    "trainer.fit_iterations=8",
    "trainer.eval_states=32",
    "trainer.progress=false",
    "logger.enabled=false",
    "threads=1",  # one thread: batched and plain products then round alike up to their own sums
    "eval.figures=false",
    "algo.uncertainty=none",  # certainty equivalence (an ensemble mode's members: test_model_ensemble.py)
]


@pytest.mark.parametrize("sampling", ["box", "trajectory"])
def test_members_are_the_runs_with_their_seeds(compose_cfg, tmp_path, sampling):
    """Identification, sampling, fits and stopping per member: the same numbers as separate runs
    (up to the rounding of batched products, amplified by the iteration: measured ≤ 1e-8 here)."""
    extra = [f"trainer.sampling={sampling}", "algo.state=window"]
    ens = train.run(compose_cfg("train", [*SMALL, *extra, "seed=3", "ensemble=3"]), out_dir=tmp_path / "ens")
    assert [m["seed"] for m in ens["members"]] == [3, 4, 5]
    nets, meta = load_networks(tmp_path / "ens" / "networks.pt")
    assert meta["seeds"] == [3, 4, 5] and nets["critic"].members == 3
    for j, seed in enumerate((3, 4, 5)):
        single = train.run(
            compose_cfg("train", [*SMALL, *extra, f"seed={seed}"]), out_dir=tmp_path / f"s{seed}"
        )
        assert ens["members"][j]["cost"] == pytest.approx(single["cost"], rel=1e-6)  # measured 3e-8
        assert ens["members"][j]["settling_time"] == single["settling_time"]
        assert ens["training"]["members"][j]["iterations"] == single["training"]["iterations"]
        alone, _ = load_networks(tmp_path / f"s{seed}" / "networks.pt")
        for name in ("model", "critic", "action"):  # the same functions (weights may drift along flat ways)
            gen = torch.Generator().manual_seed(j)
            X = 2 * torch.rand(64, nets[name].in_dim, dtype=torch.float64, generator=gen) - 1  # in the box
            with torch.no_grad():
                f, g = TanhNet.forward(nets[name], X)[j], TanhNet.forward(alone[name], X)  # the stacked input
                torch.testing.assert_close(f, g, rtol=1e-3, atol=1e-4)  # measured 1e-5: rounding, amplified


def test_ensemble_metrics_hold_every_member_and_their_summary(compose_cfg, tmp_path):
    m = train.run(compose_cfg("train", [*SMALL, "ensemble=3"]), out_dir=tmp_path)
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk["ensemble"] == 3 and len(on_disk["members"]) == 3
    costs = [x["cost"] for x in m["members"] if not x["diverged"]]
    summary = on_disk["summary"]
    assert summary["runs"] == 3 and summary["settled"] == sum(x["settled"] for x in m["members"])
    assert summary["cost"]["min"] == min(costs) and summary["cost"]["max"] == max(costs)
    assert on_disk["cost"] == pytest.approx(sorted(costs)[len(costs) // 2])  # the median of three
    training = json.loads((tmp_path / "training.json").read_text())
    assert [x["seed"] for x in training["members"]] == [0, 1, 2]
    assert all(x["history"] for x in training["members"])


def test_stopped_members_keep_their_weights_while_the_others_go_on(compose_cfg, tmp_path):
    """With i_max large and eps loose, members converge at different iterations; a stopped member's
    networks are not touched by the later iterations of the others. All members converge here: a
    training that oscillates unconverged to i_max amplifies the rounding of batched products about
    100-fold per iteration (measured with trajectory states: 1e-13 at i = 1, 2e-6 at i = 5, 1e-2 at
    i = 6), so only converged members can be compared with separate runs."""
    cfg = compose_cfg("train", [*SMALL, "ensemble=4", "seed=0", "trainer.i_max=15", "trainer.eps=0.1"])
    m = train.run(cfg, out_dir=tmp_path / "ens")
    iterations = [x["iterations"] for x in m["training"]["members"]]
    assert len(set(iterations)) > 1, iterations  # they did stop at different iterations
    assert all(x["status"] == "converged" for x in m["training"]["members"])
    nets, _ = load_networks(tmp_path / "ens" / "networks.pt")
    first, last = iterations.index(min(iterations)), iterations.index(max(iterations))
    for j in (first, last):  # the one that stopped first, and one that went on after it
        cfg = compose_cfg("train", [*SMALL, f"seed={j}", "trainer.i_max=15", "trainer.eps=0.1"])
        single = train.run(cfg, out_dir=tmp_path / f"alone{j}")
        assert single["training"]["iterations"] == iterations[j]
        assert single["training"]["status"] == m["training"]["members"][j]["status"]
        if single["cost"] is not None:
            assert m["members"][j]["cost"] == pytest.approx(single["cost"], rel=1e-6)  # measured 1.5e-8
        alone, _ = load_networks(tmp_path / f"alone{j}" / "networks.pt")
        for name in ("critic", "action"):  # rounding of batched products, amplified: measured 3e-6
            for p, q in zip(nets[name].parameters(), alone[name].parameters(), strict=True):
                torch.testing.assert_close(p[j], q[0], rtol=1e-4, atol=1e-6)


def test_per_member_tensorboard_curves(compose_cfg, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = compose_cfg(
        "train", [*(o for o in SMALL if not o.startswith("logger")), "ensemble=2", "trainer.i_max=2"]
    )
    train.run(cfg, out_dir=tmp_path)
    acc = EventAccumulator(str(tmp_path))
    acc.Reload()
    assert {"iter/V_model/seed0", "iter/V_model/seed1", "critic/loss/seed1"} <= set(acc.Tags()["scalars"])


def test_select_and_assign_are_inverse():
    torch.manual_seed(0)
    net = TanhNet.stack([CriticNet(3, 2, hidden=4) for _ in range(5)])
    sub = net.select([1, 3])
    X = torch.randn(2, 7, 3, dtype=torch.float64)
    torch.testing.assert_close(sub(X)[1], net.member(3)(X[1]), rtol=0, atol=0)
    with torch.no_grad():
        for p in sub.parameters():
            p.mul_(2)
    before = net.member(0).v.clone()
    net.assign([1, 3], sub)
    torch.testing.assert_close(net.member(3).w, sub.member(1).w)
    torch.testing.assert_close(net.member(0).v, before)  # the others untouched
    torch.testing.assert_close(net.select([1, 3]).v, sub.v)
