"""One name per run's method: the critic view, the uncertainty mode and the training delay schedule.

The summary line of ``python -m dhp_torch.train``, the report's table rows and its figure titles all
name a trained controller here, so that ``algo=dhp_window`` never reads as plain ``dhp``:

- the *critic view* (``algo.state``): ``dhp`` for the paper's view (critic λ̂(x(k)), action
  û(x(k), x(k−τ))), ``dhp/window`` for the delay window z(k) = [x(k), …, x(k−b)];
- the *uncertainty mode* (``algo.uncertainty``): nothing for the paper's certainty equivalence
  (``none``), else its name (``expected``, ``worst_case``, ``ensemble``);
- the *training delay schedule*: ``trained tau=2`` for one training delay, ``trained at each`` when
  every evaluation delay was also the training delay;
- what a window entry carries beside the state (``algo.phase``), as the member of :data:`COLUMN_LABELS`
  says: nothing for the paper's, ``phase h=3 (F(k) periodic in k, one clock)`` for a phase-aware row
  (registered by :mod:`dhp_torch.variants.phase_deploy`), which assumes :data:`PHASE_ASSUMPTION` of the
  plant.

Only plain strings in, plain strings out: the module imports nothing of the package but its registry.
"""

from __future__ import annotations

from dhp_torch.core.registry import Family, columns_name

WINDOW = "window"
"""``algo.state`` of the delay-window view (configs/algo/dhp_window.yaml)."""
NO_UNCERTAINTY = ("", "none", None)
"""``algo.uncertainty`` values of the paper's certainty equivalence: not named in a label."""
AT_EACH = "trained at each"
"""The schedule of runs trained at the delay they are evaluated at (experiment=table1_each)."""
SEP = ", "
PHASE_ASSUMPTION = (
    "assumes F(k) is a periodic function of the plant's absolute step k, with the same clock in the "
    "identification data and at run time"
)
"""What a phase-aware row (``algo.phase`` ≥ 1) assumes: it learns ω from the samples' steps k and reads k's
clock at run time, so on a deterministic periodic F(k) it effectively learns F(k) itself."""
DUAL_MODE_CHOICE = (
    "its weight 10 and radius 0.3 were chosen by t_s and J on Example 2's true plant from its φ "
    "(held-out seeds 100-104, τ = 4)"
)
"""How the dual-mode law's settings of the tables were chosen (``experiments/terminal.py``)."""


COLUMN_LABELS: Family = Family("algo.phase")
"""What a run's labels say of the columns its window entries carry beside the state, by the name
:func:`~dhp_torch.core.registry.columns_name` gives ``algo.phase`` (that of its member of
:data:`~dhp_torch.dynamics.state.COLUMNS`). A member has

- ``text(phase)``: its part of a controller's name ("": none);
- ``steps``: whether such a controller reads the step k at run time (what it knows,
  :func:`dhp_torch.report.records.knows`);
- ``note(value)``: what the report's table of what each controller knows adds to the name of a row
  that set ``algo.phase`` to ``value``."""


@COLUMN_LABELS.register("none")
class NoColumnLabels:
    """The paper's window entry: its labels say nothing of it."""

    steps = False

    @staticmethod
    def text(phase) -> str:
        return ""

    @staticmethod
    def note(value) -> str:
        return ""

    @staticmethod
    def sized_note(value) -> str:
        return ""


def columns_label(phase):
    """The member of :data:`COLUMN_LABELS` for a set or recorded ``algo.phase``."""
    return COLUMN_LABELS.get(columns_name(phase))


def phase_text(phase: int | None) -> str:
    """``algo.phase`` as a label part: "" for a phase-blind controller, else ``phase h=3 (…)``."""
    return columns_label(phase).text(phase)


def critic_view(algo: str, state: str | None = None) -> str:
    """The controller's name with its critic view: ``dhp``, ``dhp/window``, ``hdp/window``.

    Parameters
    ----------
    algo
        The controller name (``dhp``) or the algo config's name (``dhp_window``).
    state
        ``algo.state`` (``current`` or ``window``), or the training record's ``state.kind``.
    """
    if algo.endswith(f"_{WINDOW}"):  # the algo config's name, e.g. dhp_window
        return f"{algo.removesuffix(f'_{WINDOW}')}/{WINDOW}"
    return f"{algo}/{WINDOW}" if state == WINDOW else algo


def uncertainty_text(uncertainty: str | None) -> str:
    """``algo.uncertainty`` as a label part: "" for the paper's mode, else the mode's name."""
    return "" if uncertainty in NO_UNCERTAINTY else str(uncertainty)


def schedule_text(train_delays: list[str | None], eval_delays: list[str | None] | None = None) -> str:
    """The training delay schedule of runs trained at ``train_delays`` and evaluated at ``eval_delays``.

    ``trained tau=2`` when all were trained at one delay, :data:`AT_EACH` when each was trained at
    its own evaluation delay (and there are several), "" for a controller that is not trained (no
    training delay), else the training delays listed.
    """
    trained = [d for d in train_delays if d]
    if not trained:
        return ""
    if eval_delays is not None and len(set(trained)) > 1:
        pairs = [(t, e) for t, e in zip(train_delays, eval_delays, strict=True) if t]
        if all(t == e for t, e in pairs):
            return AT_EACH
    unique = list(dict.fromkeys(trained))
    return f"trained {'/'.join(unique)}"


def method_label(
    algo: str,
    state: str | None = None,
    uncertainty: str | None = None,
    schedule: str = "",
    sep: str = SEP,
    phase: int | None = None,
) -> str:
    """``dhp/window, expected, trained tau=2``: the critic view, the uncertainty mode, the schedule, and
    for a phase-aware controller its phase (:func:`phase_text`).

    Each part is left out where it is empty (a classical controller has only its name).
    """
    parts = [critic_view(algo, state), uncertainty_text(uncertainty), schedule, phase_text(phase)]
    return sep.join(p for p in parts if p)


def sized_uncertainty(metrics: dict) -> str | None:
    """The planning mode a run chose with ``algo.uncertainty: null`` (metrics.json's
    ``uncertainty_sized``; ``None``: the run gave its mode, or predates the key)."""
    sized = metrics.get("uncertainty_sized")
    return sized.get("mode") if isinstance(sized, dict) else None


def run_label(metrics: dict, uncertainty: str | None = None) -> str:
    """The method of one run from its metrics.json: the view from its training record's ``state``.

    The training delay is not part of this label: the summary line prints it beside the evaluation
    delay (``train tau=2 → eval tau=3``).
    """
    training = metrics.get("training") if isinstance(metrics.get("training"), dict) else {}
    state = training.get("state") if isinstance(training.get("state"), dict) else {}
    if uncertainty is None:  # algo.uncertainty: null, the mode the run sized from its data
        uncertainty = sized_uncertainty(metrics)
    return method_label(
        str(metrics.get("controller")), state.get("kind"), uncertainty, phase=state.get("phase")
    )
