"""tests/apps.py: an app run through the pre-imported helper answers as ``python -m`` does."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from tests import apps

RUNNERS = (subprocess.run, apps.run)
CRASH = "import sys\nprint('before the fault', flush=True)\nraise RuntimeError('a fault')\n"


def both(folder, args: list[str]) -> tuple[subprocess.CompletedProcess, subprocess.CompletedProcess]:
    """``args`` as a real subprocess, then through the helper, in ``folder`` (a traceback names it)."""
    ran = [runner(args, cwd=folder, capture_output=True, text=True, timeout=120) for runner in RUNNERS]
    return ran[0], ran[1]


def same(real: subprocess.CompletedProcess, forked: subprocess.CompletedProcess) -> None:
    assert (forked.returncode, forked.stdout, forked.stderr) == (real.returncode, real.stdout, real.stderr)
    assert forked.args == real.args


def test_a_success_is_the_subprocess(tmp_path):
    real, forked = both(tmp_path, [sys.executable, "-m", "dhp_torch.evaluate", "--help"])
    same(real, forked)
    assert real.returncode == 0 and "== python -m dhp_torch.evaluate ==" in real.stdout


def test_a_config_error_is_the_subprocess(tmp_path):
    real, forked = both(tmp_path, [sys.executable, "-m", "dhp_torch.train", "delay.tau=-3"])
    same(real, forked)
    assert real.returncode == 2 and real.stderr == "error: config key 'delay.tau': must be ≥ 0, got -3\n"
    assert list(tmp_path.iterdir()) == []  # no folder left behind


@pytest.mark.parametrize("how", [["-m", "crash_module"], ["-c", CRASH]], ids=["module", "code"])
def test_a_crash_is_the_subprocess(tmp_path, how):
    """An uncaught exception: status 1, what was printed before it, Python's own traceback."""
    (tmp_path / "crash_module.py").write_text(CRASH)
    real, forked = both(tmp_path, [sys.executable, *how])
    same(real, forked)
    assert real.returncode == 1 and real.stdout == "before the fault\n"
    assert real.stderr.startswith("Traceback (most recent call last):\n")
    assert real.stderr.endswith("RuntimeError: a fault\n")


@pytest.mark.parametrize(
    "code",
    [
        "import sys; print('out'); sys.exit(3)",
        "import sys; sys.exit('a message')",
        "import os; os.kill(os.getpid(), 9)",
    ],
    ids=["status", "message", "signal"],
)
def test_exit_codes_are_the_subprocess(tmp_path, code):
    same(*both(tmp_path, [sys.executable, "-c", code, "an-argument"]))


def test_the_child_takes_the_folder_environment_and_arguments(tmp_path):
    code = "import os, sys; print(os.getcwd(), os.environ['ONLY_HERE'], sys.argv[1:], sys.path[0] == '')"
    env = {**os.environ, "ONLY_HERE": "yes"}
    done = apps.run(
        [sys.executable, "-c", code, "a", "b"], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert done.stdout == f"{tmp_path} yes ['a', 'b'] True\n" and "ONLY_HERE" not in os.environ


def test_a_timeout_kills_the_child(tmp_path):
    started = time.monotonic()
    with pytest.raises(subprocess.TimeoutExpired):
        apps.run([sys.executable, "-c", "import time; time.sleep(60)"], cwd=tmp_path, timeout=0.5)
    assert time.monotonic() - started < 30


def test_a_child_can_be_signalled_by_its_pid(tmp_path):
    proc = apps.popen(
        [sys.executable, "-c", "import time; print('up', flush=True); time.sleep(60)"], text=True
    )
    deadline = time.monotonic() + 60
    while proc.output()[0] != "up\n" and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None
    os.kill(proc.pid, signal.SIGTERM)
    assert proc.wait(timeout=30) == -signal.SIGTERM
    assert proc.communicate() == ("up\n", "")


def test_only_a_command_of_this_interpreter_is_taken():
    with pytest.raises(ValueError, match="not a command of this interpreter"):
        apps.run(["python3", "-m", "dhp_torch.train"])
    with pytest.raises(ValueError, match="only"):
        apps.run([sys.executable, "-X", "dev", "-m", "dhp_torch.train"])
