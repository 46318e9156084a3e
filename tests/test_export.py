"""Export (dhp_torch/export.py): the action network as ONNX and TorchScript, checked against predict()."""

from __future__ import annotations

import os
import sys
import warnings

import numpy as np
import onnxruntime
import pytest
import torch

from dhp_torch import export
from dhp_torch.config import ConfigError
from dhp_torch.exporting import policy
from tests import apps
from tests.test_api import TINY


@pytest.fixture
def agent(tiny_agent):
    """The session's tiny DHP run on Example 1 at τ = 2 (Ad ≠ 0, F(k) = cos k, γ² = 0.1), the paper's view."""
    return tiny_agent


@pytest.fixture(scope="module")
def window_run(tmp_path_factory):
    """A saved run folder: DHP in the window view (b = 2), an ensemble of two members."""
    from dhp_torch import DHP

    path = tmp_path_factory.mktemp("window_run")
    DHP("example1", 2, seed=3, state="window", ensemble=2, **TINY).learn(path).save(path)
    return path


def _states(count: int, width: int, seed: int) -> np.ndarray:
    """Observations other than the export's own check states: wider than the box, any batch size."""
    return np.random.default_rng(seed).uniform(-3.0, 3.0, size=(count, width))


def _session(path) -> onnxruntime.InferenceSession:
    return onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def test_onnx_of_the_paper_view_is_predict(agent, tmp_path):
    """obs (batch, 2n) = [x(k), x(k−τ)], u (batch, m), any batch; u equals predict() to rounding."""
    record = agent.export(tmp_path / "policy.onnx", dtype="float64")
    assert record["input"] == {"name": "obs", "shape": ["batch", 4], "layout": "[x(k), x(k-tau(k))]"}
    assert record["output"] == {"name": "u", "shape": ["batch", 1]} and record["max_abs_error"] <= 1e-10
    session = _session(tmp_path / "policy.onnx")
    (inp,), (out,) = session.get_inputs(), session.get_outputs()
    assert (inp.name, inp.shape, inp.type) == ("obs", ["batch", 4], "tensor(double)")
    assert (out.name, out.shape) == ("u", ["batch", 1])
    for count in (1, 7, 1000):
        obs = _states(count, 4, seed=count)
        u = session.run(["u"], {"obs": obs})[0]
        np.testing.assert_allclose(u, agent.predict(obs), rtol=0, atol=1e-10)
    x, x_del = obs[:, :2], obs[:, 2:]
    assert np.abs(agent.predict(x, x_del) - agent.predict(x_del, x)).max() > 1e-3  # the order matters
    meta = session.get_modelmeta().custom_metadata_map
    assert meta["view"] == "current" and meta["n"] == "2" and meta["b"] == "0"
    assert meta["plant"] == "example1" and meta["train_delay"] == "tau=2" and meta["dtype"] == "float64"
    assert oct(os.stat(tmp_path / "policy.onnx").st_mode & 0o777) == oct(0o666 & ~_umask())


def test_onnx_takes_a_float32_array_by_default(agent, tmp_path):
    """An onnxruntime caller's float32 observations (the envs' dtype) run as they are; the file says so."""
    record = agent.export(tmp_path / "policy.onnx")
    session = _session(tmp_path / "policy.onnx")
    assert record["dtype"] == "float32" and session.get_inputs()[0].type == "tensor(float)"
    assert session.get_modelmeta().custom_metadata_map["dtype"] == "float32"
    obs = _states(50, 4, seed=5).astype(np.float32)
    u = session.run(["u"], {"obs": obs})[0]
    assert u.dtype == np.float32 and record["max_abs_error"] <= 1e-5
    np.testing.assert_allclose(u, agent.predict(obs.astype(np.float64)), rtol=0, atol=1e-5)
    torchscript = agent.export(tmp_path / "policy.pt", format="torchscript")
    assert torchscript["dtype"] == "float64"  # TorchScript keeps the package's precision


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_the_app_exports_every_member_of_a_window_run_in_float32(compose_cfg, window_run, tmp_path):
    """The window view's obs is [x(k), x(k−1), x(k−2)] (batch, (b+1)n); member=all adds a leading axis."""
    from dhp_torch.api import load

    out = tmp_path / "deep" / "members.onnx"
    cfg = compose_cfg("export", [f"run={window_run}", f"out={out}", "member=all", "dtype=float32"])
    record = export.run(cfg)
    assert record["input"]["shape"] == ["batch", 6] and record["output"]["shape"] == [2, "batch", 1]
    assert record["max_abs_error"] <= 1e-5 and record["member"] == "all"
    assert "float32" in export.summary(record) and str(out) in export.summary(record)
    session = _session(out)
    assert session.get_inputs()[0].type == "tensor(float)"
    agent = load(window_run)
    obs = _states(50, 6, seed=1)
    u = session.run(["u"], {"obs": obs.astype(np.float32)})[0]
    want = agent.predict(obs)  # (members, batch, m)
    assert u.shape == want.shape == (2, 50, 1)
    np.testing.assert_allclose(u, want, rtol=0, atol=1e-5)
    assert np.abs(want[0] - want[1]).max() > 1e-3  # two different members
    flipped = obs.reshape(50, 3, 2)[:, ::-1].reshape(50, 6)
    assert np.abs(agent.predict(flipped) - want).max() > 1e-3  # the order of the lags matters


def test_torchscript_of_one_member(window_run, tmp_path):
    from dhp_torch.api import load

    agent = load(window_run)
    record = agent.export(tmp_path / "member1.pt", format="torchscript", member=1)
    assert record["member"] == 1 and record["max_abs_error"] <= 1e-12
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch deprecates TorchScript
        module = torch.jit.load(str(tmp_path / "member1.pt"))
    obs = _states(9, 6, seed=2)
    with torch.no_grad():
        u = module(torch.as_tensor(obs)).numpy()
    np.testing.assert_allclose(u, agent.predict(obs)[1], rtol=0, atol=1e-12)


def test_a_policy_never_fitted_exports_u_0(tmp_path):
    """i_max = 1 stops after iteration 0, which fits only the critic: predict() and the file give u = 0."""
    from dhp_torch import DHP

    unfitted = DHP("example1", 2, seed=0, **{**TINY, "i_max": 1}).learn()
    assert unfitted.action_fitted() == [False]
    unfitted.export(tmp_path / "zero.pt", format="torchscript", unverified=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        module = torch.jit.load(str(tmp_path / "zero.pt"))
    obs = _states(5, 4, seed=4)
    assert np.abs(unfitted.action(torch.as_tensor(obs)).detach().numpy()).max() > 1e-3  # random weights
    with torch.no_grad():
        assert np.abs(module(torch.as_tensor(obs)).numpy()).max() == 0.0


def test_a_file_that_disagrees_with_predict_is_not_written(agent, tmp_path, monkeypatch):
    """The check runs on the temporary file: a wrong export raises and leaves nothing behind."""
    write = policy._write_torchscript

    def off_by_a_bit(policy, example, path):
        with torch.no_grad():
            policy.action.w.add_(1e-3)
        write(policy, example, path)

    monkeypatch.setattr(policy, "_write_torchscript", off_by_a_bit)
    with pytest.raises(RuntimeError, match="differing from predict"):
        agent.export(tmp_path / "wrong.pt", format="torchscript")
    assert list(tmp_path.iterdir()) == []
    assert agent.predict([1.0, -1.0, 1.0, -1.0]) == pytest.approx(agent.predict([1.0, -1.0], [1.0, -1.0]))


def test_bad_settings_name_their_key(agent, compose_cfg, tmp_path):
    with pytest.raises(ConfigError, match="'format'"):
        agent.export(tmp_path / "p.onnx", format="tflite")
    with pytest.raises(ConfigError, match="'member'"):
        agent.export(tmp_path / "p.onnx", member=1)
    with pytest.raises(ConfigError, match="'dtype'"):
        agent.export(tmp_path / "p.onnx", dtype="float16")
    with pytest.raises(ConfigError, match=r"'out'.*folder"):
        agent.export(tmp_path)
    with pytest.raises(ConfigError, match="'run'"):
        export.run(compose_cfg("export", [f"run={tmp_path}", f"out={tmp_path / 'p.onnx'}"]))
    with pytest.raises(ConfigError, match="'out'"):
        export.run(compose_cfg("export", [f"run={tmp_path}"]))  # out=??? : not given
    assert list(tmp_path.iterdir()) == []


def test_the_app_says_one_line_and_exits_2(window_run, tmp_path):
    """A damaged networks.pt: one line, exit 2, nothing written (no log, no outputs/ in the cwd)."""
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    for name in ("run_config.json", "training.json"):
        (damaged / name).write_bytes((window_run / name).read_bytes())
    (damaged / "networks.pt").write_bytes((window_run / "networks.pt").read_bytes()[:200])
    proc = apps.run(
        [sys.executable, "-m", "dhp_torch.export", f"run={damaged}", f"out={tmp_path / 'p.onnx'}"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "damaged" in proc.stderr, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["damaged"]
