"""The house's layout: no import circle, few arrows up the floors, no god class (issue 19).

Imports are read with :mod:`ast` from the source, never by importing. A module-level import counts
(also inside ``if``/``try`` at module level); imports under ``if TYPE_CHECKING:`` and imports inside
functions do not: those run late, after every module is loaded, so they cannot close a circle at
import time. The upward-arrow measure is reported for both.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "dhp_torch"

FLOORS: dict[int, tuple[str, ...]] = {
    # Leaves: constants and plain helpers that import nothing of the package.
    0: (
        "constants",
        "errors",
        "divergence",
        "artifacts",
        "paper",
        "metrics",
        "verdict",
        "hparams",
        "observers",
        "labels",
        "lockstep",
    ),
    # The config's validation helpers and the run-folder plumbing built on them.
    1: ("config", "paths", "presets", "runtime", "sweeps", "provenance"),
    # The objects of the maths: plants, delays, networks, the state X.
    2: ("plants", "delays", "networks", "state", "lm", "ensemble", "data", "phase"),
    # What is built from them: algorithms, state sources, fits, identification, simulation,
    # verification, checkpoints, and the analysis and bound computations.
    3: (
        "algorithms",
        "sampling",
        "fits",
        "identification",
        "simulate",
        "verify",
        "checkpoint",
        "builders",
        "bound",
        "analysis",
        "envs",
        "cache",
        "resume",
        "figures",
        "delay_estimate",
        "terminal",
        "warm_start",
        "operating_box",
    ),
    # The loop of Algorithm 1 and its observers.
    4: ("trainer", "fit_step", "members", "callbacks", "change"),
    # The run's stages.
    5: ("pipeline",),
    # The faces: the package root, the Python API, the Hydra apps, the report.
    6: ("__init__", "api", "tools", "train", "evaluate", "analyze", "export", "report", "benchmarks"),
}

MAX_UPWARD = 5
MAX_CLASS_LINES = 250


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__" and len(parts) > 1:
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _floor(module: str) -> int:
    """The floor of ``dhp_torch.x.y``: the floor that names ``x`` (the root is a face)."""
    parts = module.split(".")
    key = "__init__" if len(parts) == 1 else parts[1]
    for floor, names in FLOORS.items():
        if key in names:
            return floor
    raise AssertionError(f"{module} has no floor in tests/test_layout.py: FLOORS")


def _imports(path: Path, modules: dict[str, Path], *, in_functions: bool) -> set[str]:
    """The ``dhp_torch`` modules that ``path`` imports (module level, optionally also in functions)."""
    found: set[str] = set()

    def visit(nodes: list[ast.stmt]) -> None:
        for node in nodes:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if in_functions:
                    visit(node.body)
                continue
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                continue
            if isinstance(node, ast.Import):
                found.update(a.name for a in node.names if a.name.split(".")[0] == "dhp_torch")
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                if node.module.split(".")[0] == "dhp_torch":
                    for alias in node.names:
                        full = f"{node.module}.{alias.name}"
                        found.add(full if full in modules else node.module)
            for field in ("body", "orelse", "finalbody"):
                sub = getattr(node, field, None)
                if isinstance(sub, list):
                    visit(sub)
            for handler in getattr(node, "handlers", []):
                visit(handler.body)

    visit(ast.parse(path.read_text(encoding="utf-8")).body)
    return found


def _graph(*, in_functions: bool = False) -> dict[str, set[str]]:
    modules = _modules()
    return {m: _imports(p, modules, in_functions=in_functions) - {m} for m, p in modules.items()}


def _is_parent(a: str, b: str) -> bool:
    """Importing ``a.b`` loads package ``a`` first; a package re-exporting its own child is no arrow."""
    return b.startswith(a + ".")


def upward_arrows(*, in_functions: bool = False) -> list[tuple[str, str]]:
    """Imports from a lower floor to a higher one."""
    return sorted(
        (m, t)
        for m, targets in _graph(in_functions=in_functions).items()
        for t in targets
        if _floor(t) > _floor(m) and not _is_parent(m, t)
    )


def cycles() -> list[list[str]]:
    """Every strongly connected set of more than one module (module-level imports)."""
    graph = _graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def strongconnect(v: str) -> None:  # Tarjan
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in graph:
        if v not in index:
            strongconnect(v)
    return found


def class_sizes() -> list[tuple[int, str]]:
    """(lines, module.Class) of every class, largest first."""
    sizes = []
    for module, path in _modules().items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef):
                sizes.append((node.end_lineno - node.lineno + 1, f"{module}.{node.name}"))
    return sorted(sizes, reverse=True)


def test_every_module_has_a_floor() -> None:
    for module in _modules():
        _floor(module)


def test_no_import_circle() -> None:
    assert cycles() == []


@pytest.mark.parametrize("in_functions", [False, True], ids=["module-level", "with-functions"])
def test_few_arrows_run_up_the_floors(in_functions: bool) -> None:
    arrows = upward_arrows(in_functions=in_functions)
    assert len(arrows) <= MAX_UPWARD, arrows


def test_no_class_over_250_lines() -> None:
    big = [(n, c) for n, c in class_sizes() if n > MAX_CLASS_LINES]
    assert big == []


def test_the_run_reads_as_a_list_of_stages_each_in_its_file() -> None:
    """dhp_torch/pipeline/__init__.py names the stages in run order, each a module that exists."""
    tree = ast.parse((PACKAGE / "pipeline" / "__init__.py").read_text(encoding="utf-8"))
    doc = ast.get_docstring(tree) or ""
    stages = next(
        ast.literal_eval(node.value)
        for node in tree.body
        if isinstance(node, ast.AnnAssign) and ast.unparse(node.target) == "STAGES"
    )
    names = [name for name, _ in stages]
    assert names == ["source", "identify", "train", "verify", "evaluate", "analyze", "save"]
    assert " → ".join(names) in doc
    modules = _modules()
    for name, module in stages:
        assert module in modules, (name, module)
        assert f"``{modules[module].relative_to(PACKAGE.parent)}``" in doc, module


def test_lower_modules_never_import_the_package_root() -> None:
    """``from dhp_torch import DTYPE`` draws an arrow to the face; the constants are a leaf."""
    graph = _graph(in_functions=True)
    offenders = [m for m, targets in graph.items() if "dhp_torch" in targets and m != "dhp_torch"]
    assert offenders == []


def test_the_trainer_never_imports_its_observers() -> None:
    assert "dhp_torch.callbacks" not in _imports(PACKAGE / "trainer.py", _modules(), in_functions=True)


def test_the_config_stays_at_the_edge() -> None:
    """The trainer, sampling, ensemble, identification and the pipeline's identify, train and evaluate
    stages take settings, never the Hydra config.

    Their settings classes are built from one plain mapping (a config section) at the edge
    (:mod:`dhp_torch.pipeline.settings`).
    """
    lower = ("trainer.py", "fit_step.py", "sampling.py", "ensemble.py", "identification.py")
    stages = ("pipeline/identify.py", "pipeline/train.py", "pipeline/evaluate.py")
    for name in (*lower, *stages):
        source = (PACKAGE / name).read_text(encoding="utf-8")
        assert "DictConfig" not in source and "omegaconf" not in source, name
        tree = ast.parse(source)
        params = {
            a.arg
            for node in ast.walk(tree)
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            for a in node.args.args + node.args.kwonlyargs
        }
        assert "cfg" not in params, name
