"""The house's layout: layers as folders, no import circle, few arrows up the floors, no god class
(issues 19 and 36).

Imports are read with :mod:`ast` from the source, never by importing. Every import counts, also one
inside a function (it runs late, but a circle it closes is a circle all the same); only imports under
``if TYPE_CHECKING:`` do not. An import may sit in a function only for an optional heavy dependency
(:data:`LATE_OK`); the others that sit there today are :data:`KNOWN_LATE`, which may only shrink.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "dhp_torch"

FLOORS: dict[str, int] = {
    # The face: the package root, the Python API and its tools, the Hydra apps, the report, export.
    "dhp_torch": 6,
    "api": 6,
    "tools": 6,
    "train": 6,
    "evaluate": 6,
    "analyze": 6,
    "export": 6,
    "exporting": 6,
    "report": 6,
    "benchmarks": 6,
    # Leaves: constants and plain helpers that import nothing of the package above them.
    "core": 0,
    # The config's validation helpers and what is built on them.
    "config": 1,
    "cli_help": 1,
    "core.presets": 1,
    "core.runtime": 1,
    "core.sweeps": 1,
    "core.provenance": 1,
    # The objects of the maths: plants, delays, networks, the state X, recordings, the clock.
    "plants": 2,
    "data": 2,
    "dynamics.delays": 2,
    "dynamics.state": 2,
    "dynamics.reads": 2,
    "models": 2,
    "dynamics.clock": 2,
    # What is built from them: algorithms, state sources, fits, identification, simulation,
    # verification, run folders, and the analysis and bound computations.
    "algorithms": 3,
    "dynamics": 3,
    "models.fits": 3,
    "models.identification": 3,
    "models.delay_estimate": 3,
    "runs": 3,
    "analysis": 3,
    "envs": 3,
    "training.verify": 3,
    "training.warm_start": 3,
    # The loop of Algorithm 1 and its observers; beside it the research variants, which register their
    # members with the families of the floors below (none of which imports them).
    "training": 4,
    "variants": 4,
    # The run's stages.
    "pipeline": 5,
}
"""A module's floor is that of its longest dotted prefix here (``dhp_torch.`` left out)."""

MAX_UPWARD = 3
MAX_TOP_MODULES = 12
MAX_FILE_LINES = 500
MAX_CLASS_LINES = 250

LATE_OK = ("onnx", "onnxruntime", "onnxscript", "cvxpy", "gymnasium", "stable_baselines3", "matplotlib")
"""Optional heavy dependencies: imported where they are used, so that the package loads without them."""

LATE_OK_OWN = ("dhp_torch.envs",)
"""The package's own Gymnasium adapters, which import gymnasium (an optional dependency) at their top."""

KNOWN_LONG: set[str] = set()
"""Files over MAX_FILE_LINES today (none: the bound's comparator and its settling-constrained form
moved to analysis/clairvoyant.py, the config became a package). To shrink only."""

KNOWN_LATE: set[tuple[str, str]] = {
    ("dhp_torch.algorithms.classical", "control"),
    ("dhp_torch.analysis.closed_loop", "control"),
    ("dhp_torch.config", "difflib"),
    ("dhp_torch.config", "errno"),
    ("dhp_torch.config", "functools"),
    ("dhp_torch.config", "hashlib"),
    ("dhp_torch.config", "hydra.core.hydra_config"),
    ("dhp_torch.config", "hydra.errors"),
    ("dhp_torch.config", "hydra.types"),
    ("dhp_torch.config", "hydra.utils"),
    ("dhp_torch.config", "importlib"),
    ("dhp_torch.config", "omegaconf"),
    ("dhp_torch.config", "os"),
    ("dhp_torch.config", "re"),
    ("dhp_torch.config", "shutil"),
    ("dhp_torch.config", "sys"),
    ("dhp_torch.config", "traceback"),
    ("dhp_torch.config", "yaml"),
    ("dhp_torch.core.hparams", "torch.utils.tensorboard.summary"),
    ("dhp_torch.core.runtime", "hydra.core.hydra_config"),
    ("dhp_torch.data.files", "pandas"),
    ("dhp_torch.data.recording", "hashlib"),
    ("dhp_torch.dynamics.delays", "omegaconf"),
    ("dhp_torch.evaluate", "hydra.core.hydra_config"),
    ("dhp_torch.exporting.policy", "importlib.util"),
    ("dhp_torch.pipeline.identify", "tqdm.auto"),
    ("dhp_torch.pipeline.save", "omegaconf"),
    ("dhp_torch.pipeline.save", "torch.utils.tensorboard"),
    ("dhp_torch.report.jobs", "hydra.core.override_parser.overrides_parser"),
    ("dhp_torch.runs.resume", "hydra.core.hydra_config"),
    ("dhp_torch.runs.resume", "omegaconf"),
    ("dhp_torch.training.callbacks", "tqdm.auto"),
    ("dhp_torch.variants.phase", "scipy.optimize"),
    ("dhp_torch.variants.terminal", "control"),
}
"""Imports inside functions today that are no optional heavy dependency (stdlib, hydra, tensorboard,
control, …; none of the package's own): they may only go. A module of the config package counts as
``dhp_torch.config``."""


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__" and len(parts) > 1:
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _floor(module: str) -> int:
    """The floor of ``dhp_torch.x.y``: that of its longest dotted prefix in :data:`FLOORS`."""
    name = module.removeprefix("dhp_torch.") if module != "dhp_torch" else module
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        prefix = ".".join(parts[:end])
        if prefix in FLOORS:
            return FLOORS[prefix]
    raise AssertionError(f"{module} has no floor in tests/test_layout.py: FLOORS")


def _config_module(module: str) -> str:
    """A module of the config package as ``dhp_torch.config``, else ``module``."""
    return "dhp_torch.config" if module.startswith("dhp_torch.config.") else module


def late_imports() -> list[tuple[str, str]]:
    """(module, imported module) of every import inside a function, outside ``TYPE_CHECKING``."""
    found = []
    for module, path in _modules().items():
        for f in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(f):
                if isinstance(node, ast.Import):
                    found.extend((module, a.name) for a in node.names)
                elif isinstance(node, ast.ImportFrom):
                    found.append((module, "." * node.level + (node.module or "")))
    return sorted(set(found))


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
    """Every strongly connected set of more than one module (imports inside functions counted)."""
    graph = _graph(in_functions=True)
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


def test_no_import_circle_even_with_imports_in_functions() -> None:
    assert cycles() == []


def test_few_arrows_run_up_the_floors() -> None:
    arrows = upward_arrows(in_functions=True)
    assert len(arrows) <= MAX_UPWARD, arrows


def test_an_import_sits_in_a_function_only_for_an_optional_heavy_dependency() -> None:
    late = [
        (m, i)
        for m, i in late_imports()
        if i.split(".")[0] not in LATE_OK
        and not i.startswith(LATE_OK_OWN)
        and (_config_module(m), i) not in KNOWN_LATE
    ]
    assert late == []
    own = [(m, i) for m, i in late_imports() if i.startswith("dhp_torch") and not i.startswith(LATE_OK_OWN)]
    assert own == []


def test_layers_are_folders_with_few_modules_at_the_top() -> None:
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert len(top) <= MAX_TOP_MODULES, top


def test_no_file_over_500_lines() -> None:
    long = {
        str(p.relative_to(PACKAGE))
        for p in PACKAGE.rglob("*.py")
        if len(p.read_text(encoding="utf-8").splitlines()) > MAX_FILE_LINES
    }
    assert long <= KNOWN_LONG, sorted(long - KNOWN_LONG)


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


BELOW_VARIANTS = (
    "core",
    "config",
    "dynamics",
    "models",
    "plants",
    "data",
    "training",
    "algorithms",
    "runs",
    "analysis",
    "exporting",
)
"""The subpackages below the research variants: the core, which variants register with (issue 36)."""


def test_the_core_never_imports_the_research_variants() -> None:
    """The variants register their members with the core's families (:mod:`dhp_torch.core.registry`);
    the core looks them up by name and never imports :mod:`dhp_torch.variants`, not even in a function.
    """
    graph = _graph(in_functions=True)
    below = [f"dhp_torch.{p}" for p in BELOW_VARIANTS]
    offenders = sorted(
        (m, t)
        for m, targets in graph.items()
        if any(m == b or m.startswith(b + ".") for b in below)
        for t in targets
        if t == "dhp_torch.variants" or t.startswith("dhp_torch.variants.")
    )
    assert offenders == []


def test_the_trainer_never_imports_its_observers() -> None:
    assert "dhp_torch.training.callbacks" not in _imports(
        PACKAGE / "training" / "trainer.py", _modules(), in_functions=True
    )


def test_the_config_stays_at_the_edge() -> None:
    """The trainer, sampling, ensemble, identification and the pipeline's identify, train and evaluate
    stages take settings, never the Hydra config.

    Their settings classes are built from one plain mapping (a config section) at the edge
    (:mod:`dhp_torch.pipeline.settings`).
    """
    lower = (
        "training/trainer.py",
        "training/fit_step.py",
        "dynamics/sampling.py",
        "models/ensemble.py",
        "models/identification.py",
    )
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
