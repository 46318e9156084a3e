"""The apps run as ``python -m dhp_torch.<app>`` would run them, without paying the start-up each time.

Starting ``python -m dhp_torch.train`` imports torch, Hydra and the package: 3-5 s of CPU before the app
does anything, and about 35 tests start an app. Here one clean helper process per pytest process (one
per xdist worker) imports them once; each request is an ``os.fork()`` of that helper whose child takes
the request's working folder, environment and ``sys.argv``, writes its fd 1 and 2 to files and runs the
module, the ``-c`` code or the script the way the interpreter does, then leaves with its exit code:
``SystemExit``'s code, 1 with Python's traceback on stderr for an uncaught exception.

:func:`run` is ``subprocess.run`` for such a command, :func:`popen` a ``subprocess.Popen`` with ``pid``,
``poll``, ``wait``, ``send_signal`` and ``communicate``. A test about the interpreter itself (what an
import loads, an environment variable read at import, a wheel) starts a real subprocess instead.

The helper never forks from the pytest process (which has threads): it is a process of its own that
runs nothing but this loop, single-threaded, and never runs a torch operation before it forks.
"""

from __future__ import annotations

import atexit
import builtins
import gc
import importlib
import io
import json
import os
import runpy
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
import types
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PRELOAD = (  # what the apps import at their start
    "torch",
    "hydra",
    "omegaconf",
    "dhp_torch.train",
    "dhp_torch.evaluate",
    "dhp_torch.analyze",
    "dhp_torch.export",
    "dhp_torch.report.cli",
)
# What the apps import on first use (a figure, an LQR, an LMI, TensorBoard, a progress bar): loaded here
# once rather than in each child. matplotlib reads MPLBACKEND when it is imported: a child's own value
# of it is not seen (no test sets one).
OPTIONAL = ("control", "cvxpy", "matplotlib.figure", "scipy.optimize", "torch.utils.tensorboard", "tqdm.auto")
SERVE = "import sys; sys.path.insert(0, sys.argv[1]); from tests.apps import serve; serve()"


# The helper process ---------------------------------------------------------------------------------
def serve() -> None:
    """The helper's loop: one JSON request a line on stdin, one JSON reply a line on stdout."""
    requests = os.fdopen(os.dup(0), "r")
    replies = os.fdopen(os.dup(1), "w")
    devnull = os.open(os.devnull, os.O_RDWR)
    os.dup2(devnull, 0)  # what the helper itself might print goes nowhere, never into the replies
    os.dup2(devnull, 1)
    site = _site_path(sys.path[2:])  # without the repository, the -c entry and PYTHONPATH: a child's own
    importlib.import_module("dhp_torch")
    with_package = set(sys.modules)  # what `python -m dhp_torch.x` has loaded before it runs x
    for name in PRELOAD:
        importlib.import_module(name)
    for name in OPTIONAL:
        try:
            importlib.import_module(name)
        except ImportError:  # not installed: the app that needs it says so itself
            pass
    assert threading.active_count() == 1, "the helper must stay single-threaded to fork safely"
    gc.freeze()  # what it imported, shared with each child: the child's collector neither walks nor copies it
    package = sys.modules["dhp_torch"].__file__
    _reply(replies, {"ready": package})
    keep = {requests.fileno(), replies.fileno()}
    for line in requests:
        request = json.loads(line)
        op = request["op"]
        if op == "start":
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
            if pid == 0:
                _child(request, keep, site, with_package)
            _reply(replies, {"pid": pid})
        elif op == "wait":
            _reply(replies, _wait(request["pid"], request["timeout"]))
        else:
            raise ValueError(f"unknown request {op!r}")


def _site_path(path: list[str]) -> list[str]:
    """``path`` without the entries of this process's PYTHONPATH (each child puts its own first)."""
    given = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    drop = {*given, *(os.path.abspath(p) for p in given)}
    return [p for p in path if p not in drop]


def _reply(replies, answer: dict) -> None:
    replies.write(json.dumps(answer) + "\n")
    replies.flush()


def _wait(pid: int, timeout: float | None) -> dict:
    """The child's return code as ``subprocess`` gives it (−N for signal N), or ``timeout`` after it."""
    deadline = None if timeout is None else time.monotonic() + timeout
    pause = 0.001
    while True:
        done, status = os.waitpid(pid, 0 if timeout is None else os.WNOHANG)
        if done:
            return {"returncode": os.waitstatus_to_exitcode(status)}
        if deadline is not None and time.monotonic() >= deadline:
            return {"timeout": True}
        time.sleep(min(pause, max(deadline - time.monotonic(), 0.0)))
        pause = min(2 * pause, 0.02)


def _child(request: dict, keep: set[int], site: list[str], with_package: set[str]) -> None:
    """The forked child: the request's folder, environment, files and command, then ``os._exit``."""
    code = 1
    try:
        for fd in keep:
            os.close(fd)
        os.chdir(request["cwd"])
        os.environ.clear()
        os.environ.update(request["env"])
        _redirect(os.open(os.devnull, os.O_RDONLY), 0)
        _redirect(os.open(request["stdout"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600), 1)
        _redirect(os.open(request["stderr"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600), 2)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        for name in PRELOAD:  # the apps themselves as a fresh process finds them: not imported yet
            if name.startswith("dhp_torch.") and name not in with_package:
                sys.modules.pop(name, None)
        code = _main(request["argv"], site, with_package)
    except BaseException:  # a fault of this module: say so on the child's stderr rather than hang
        traceback.print_exc()
    finally:
        os._exit(code)


def _redirect(fd: int, target: int) -> None:
    os.dup2(fd, target)
    os.close(fd)


def _main(argv: list[str], site: list[str], with_package: set[str]) -> int:
    """Run ``python <argv>`` in this process as the interpreter would and return its exit code."""
    given = [os.path.abspath(p) for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    path = [*given, *site]
    try:
        try:
            if argv[0] == "-m":
                module = argv[1]
                sys.argv = ["-m", *argv[2:]]
                sys.path[:] = [os.getcwd(), *path]
                if module not in with_package:  # a fresh `-m` finds it unloaded: run it, do not reuse it
                    sys.modules.pop(module, None)
                # what `python -m` itself calls, so that a traceback shows the interpreter's frames
                runpy._run_module_as_main(module, alter_argv=True)
            elif argv[0] == "-c":
                sys.argv = ["-c", *argv[2:]]
                sys.path[:] = ["", *path]
                _exec(compile(argv[1], "<string>", "exec"), None)
            else:
                script = os.path.abspath(argv[0])
                sys.argv = list(argv)
                sys.path[:] = [os.path.dirname(os.path.realpath(script)), *path]
                _exec(compile(Path(script).read_bytes(), argv[0], "exec"), argv[0])
            code = 0
        except SystemExit as exc:
            code = _exit_code(exc.code)
        except KeyboardInterrupt as exc:  # Python prints it and dies of SIGINT, as here
            _print_uncaught(exc)
            _finish()
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGINT)
            code = 1
        except BaseException as exc:
            _print_uncaught(exc)
            code = 1
        _finish()
    except SystemExit as exc:  # raised by an exit handler
        code = _exit_code(exc.code)
    return code


def _print_uncaught(exc: BaseException) -> None:
    """Python's report of an uncaught exception, without the frames of this module that ran the code."""
    tb = exc.__traceback__
    while tb is not None and tb.tb_frame.f_code.co_filename == __file__:
        tb = tb.tb_next
    exc = exc.with_traceback(tb)
    sys.excepthook(type(exc), exc, exc.__traceback__)


def _exec(code: types.CodeType, file: str | None) -> None:
    main = types.ModuleType("__main__")
    main.__dict__["__builtins__"] = builtins
    if file is not None:
        main.__file__ = file
    sys.modules["__main__"] = main
    exec(code, main.__dict__)


def _exit_code(code: object) -> int:
    """The exit code of ``SystemExit(code)``: None is 0, an int itself, anything else printed and 1."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code & 0xFF
    print(code, file=sys.stderr)
    return 1


def _finish() -> None:
    """What the interpreter does at its end: wait for threads, run the exit handlers, flush."""
    shutdown = getattr(threading, "_shutdown", None)
    if shutdown is not None:
        shutdown()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass


# The pytest side ------------------------------------------------------------------------------------
class Launcher:
    """One helper process, started on first use; :func:`run` and :func:`popen` go through it."""

    def __init__(self) -> None:
        self.folder = Path(tempfile.mkdtemp(prefix="dhp-apps-"))
        self.log = open(self.folder / "helper.log", "w")  # the helper's stderr, for its own faults
        self.proc = subprocess.Popen(
            [sys.executable, "-c", SERVE, str(ROOT)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self.log,
            text=True,
            cwd=self.folder,
        )
        self.count = 0
        ready = self._ask(None)
        package = sys.modules["dhp_torch"].__file__
        assert ready["ready"] == package, f"the helper imported {ready['ready']}, the tests {package}"

    def _ask(self, request: dict | None) -> dict:
        if request is not None:
            self.proc.stdin.write(json.dumps(request) + "\n")
            self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("the app helper died:\n" + (self.folder / "helper.log").read_text()[-3000:])
        return json.loads(line)

    def start(self, args: Sequence[str], cwd, env) -> tuple[int, Path, Path]:
        """Fork a child for ``[sys.executable, *argv]``; its pid and the files of its fd 1 and 2."""
        self.count += 1
        out, err = self.folder / f"{self.count}.out", self.folder / f"{self.count}.err"
        request = {
            "op": "start",
            "argv": _python_argv(args),
            "cwd": os.fspath(cwd if cwd is not None else os.getcwd()),
            "env": dict(os.environ if env is None else env),
            "stdout": str(out),
            "stderr": str(err),
        }
        return self._ask(request)["pid"], out, err

    def wait(self, pid: int, timeout: float | None) -> int | None:
        answer = self._ask({"op": "wait", "pid": pid, "timeout": timeout})
        return answer.get("returncode")

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=60)
        self.log.close()
        shutil.rmtree(self.folder, ignore_errors=True)


def _python_argv(args: Sequence[str]) -> list[str]:
    """``[sys.executable, "-m", module, ...]`` (``-c`` code, a script) → what follows the interpreter."""
    args = [os.fspath(a) for a in args]
    if not args or args[0] != sys.executable:
        raise ValueError(f"not a command of this interpreter: {args[:3]}")
    argv = args[1:]
    flag = argv[0] if argv else "-"
    if (flag in ("-m", "-c") and len(argv) < 2) or (flag.startswith("-") and flag not in ("-m", "-c")):
        raise ValueError(f"only `-m module`, `-c code` or a script: {args[:3]}")
    return argv


_launcher: Launcher | None = None


def launcher() -> Launcher:
    """This process's helper, started on first use and closed when the process ends."""
    global _launcher
    if _launcher is None:
        _launcher = Launcher()
        atexit.register(_launcher.close)
    return _launcher


class AppProcess:
    """An app started through the helper: the parts of ``subprocess.Popen`` the tests use."""

    def __init__(self, args: Sequence[str], cwd=None, env=None, text: bool = False) -> None:
        self.args = list(args)
        self.text = text
        self.returncode: int | None = None
        self.pid, self._out, self._err = launcher().start(self.args, cwd, env)

    def poll(self) -> int | None:
        if self.returncode is None:
            self.returncode = launcher().wait(self.pid, 0.0)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is None:
            self.returncode = launcher().wait(self.pid, timeout)
            if self.returncode is None:
                raise subprocess.TimeoutExpired(self.args, timeout)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def output(self) -> tuple[str | bytes, str | bytes]:
        """What the child has written to fd 1 and fd 2 so far (str for ``text=True``, decoded as
        ``subprocess`` decodes); nothing before the child has opened its files."""
        found = [f.read_bytes() if f.is_file() else b"" for f in (self._out, self._err)]
        if self.text:  # the locale's encoding and universal newlines, as subprocess's text mode
            return tuple(io.TextIOWrapper(io.BytesIO(b)).read() for b in found)
        return found[0], found[1]

    def communicate(self, timeout: float | None = None) -> tuple[str | bytes, str | bytes]:
        try:
            self.wait(timeout)
        except subprocess.TimeoutExpired as exc:
            exc.output, exc.stderr = self.output()
            raise
        found = self.output()
        self._out.unlink(missing_ok=True)
        self._err.unlink(missing_ok=True)
        return found


def popen(args: Sequence[str], *, cwd=None, env=None, text: bool = False) -> AppProcess:
    """``subprocess.Popen(args, ...)`` through the helper; fd 1 and 2 are kept for ``communicate``."""
    return AppProcess(args, cwd=cwd, env=env, text=text)


def run(
    args: Sequence[str],
    *,
    cwd=None,
    env=None,
    timeout: float | None = None,
    capture_output: bool = False,
    text: bool = False,
    check: bool = False,
) -> subprocess.CompletedProcess:
    """``subprocess.run(args, ...)`` for ``[sys.executable, "-m", "dhp_torch.<app>", ...]`` through the
    helper; on a timeout the child is killed and ``subprocess.TimeoutExpired`` raised, as there."""
    proc = popen(args, cwd=cwd, env=env, text=text)
    try:
        out, err = proc.communicate(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise
    if not capture_output:  # as an uncaptured subprocess would have shown them
        sys.stdout.write(out if text else out.decode(errors="replace"))
        sys.stderr.write(err if text else err.decode(errors="replace"))
        out = err = None
    done = subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
    if check:
        done.check_returncode()
    return done
