"""The analysis stage: robustness to the delay and to the uncertainty, then the whole record.

:func:`analyze` gathers stability, robustness and the gap to the clairvoyant bound of a trained
controller (``python -m dhp_torch.analyze``, ``agent.analyze()``); :func:`write_analysis` writes it.
The linearisation it builds on is :mod:`dhp_torch.analysis.closed_loop`.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import torch

from dhp_torch.algorithms.base import Controller
from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.algorithms.guaranteed_cost import GuaranteedCost
from dhp_torch.analysis.bound import clairvoyant_bounds
from dhp_torch.analysis.closed_loop import (
    ANALYSIS_FIGURE,
    ANALYSIS_FILE,
    ANALYSIS_SUMMARY,
    AnalysisSettings,
    _radii,
    linearize,
    model_matrices,
    spectral_radius,
)
from dhp_torch.config import ConfigError, affordable
from dhp_torch.core.artifacts import atomic_write, save_figure, write_json
from dhp_torch.core.labels import critic_view
from dhp_torch.core.metrics import controllable_gap, fixed_cost, gap, least_cost
from dhp_torch.core.observers import StepProgress
from dhp_torch.dynamics.delays import ConstantDelay, DelaySchedule, RandomDelay
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.plants import Plant
from dhp_torch.plants.uncertainty import Uncertainty

__all__ = ["analyze"]


def _with_F(plant: Plant, F: Uncertainty) -> Plant:
    p = copy.copy(plant)
    p.F = F
    return p


def _histories(plant: Plant, L: int, count: int, seed: int) -> torch.Tensor:
    """φ of the plant first, then ``count`` constant histories uniform in the box: ``(1 + count, L, n)``."""
    g = torch.Generator().manual_seed(seed)
    x0 = (2 * torch.rand(count, plant.n, generator=g, dtype=torch.float64) - 1) * plant.box_x
    phi = plant.initial_history(L - 1).unsqueeze(0)
    return torch.cat((phi, x0.unsqueeze(1).expand(count, L, plant.n)))


def _outcomes(plant: Plant, controller: Controller, delay: DelaySchedule, phi: torch.Tensor) -> list[dict]:
    """J, t_s, settled of each member × history (member-major), one closed loop per row."""
    E = getattr(controller, "members", 1)
    traj = simulate(plant, controller, delay, phi=phi.repeat(E, 1, 1))
    out = []
    for r in range(traj.x.shape[0]):
        m = traj.metrics(plant, r)
        out.append({"cost": m["cost"], "settling_time": m["settling_time"], "settled": m["settled"]})
    return out


def _aggregate(rows: list[dict]) -> dict:
    costs = [r["cost"] if r["cost"] is not None else math.inf for r in rows]
    t_s = [r["settling_time"] for r in rows if r["settling_time"] is not None]
    return {
        "runs": len(rows),
        "settled": sum(bool(r["settled"]) for r in rows),
        "J_median": _finite(float(np.median(costs))) if costs else None,
        "t_s_median": float(np.median(t_s)) if t_s else None,
    }


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _comparators(plant: Plant, delay: DelaySchedule) -> dict[str, Controller]:
    """The exact-delay LQR of the nominal plant, and the guaranteed-cost LMI controller if feasible."""
    out: dict[str, Controller] = {"lqr": AugmentedLQR(plant, delay)}
    try:
        out["guaranteed_cost"] = GuaranteedCost(plant, delay)
    except Exception:  # infeasible LMI, or a plant without H, E: the comparator does not exist here
        pass
    return out


def robustness(agent, settings: AnalysisSettings, progress: Callable[[str], None] = lambda s: None) -> dict:
    """J, t_s and success of the learned controller beside the comparators over the scenarios."""
    plant, view = agent.plant, agent.view
    train = agent.delay
    b = max(train.bound, 2)
    L = max(b, view.history_len) + 1
    phi = plant.initial_history(L - 1).unsqueeze(0)
    learned = agent.controller
    scenarios: dict[str, list[tuple[str, Plant, DelaySchedule, torch.Tensor]]] = {}
    if isinstance(getattr(plant, "F", None), Uncertainty):
        F_cases = np.linspace(-1.0, 1.0, settings.F_values)
        scenarios["constant_F"] = [
            (f"F={f:+.2f}", _with_F(plant, Uncertainty("constant", value=float(f))), train, phi)
            for f in F_cases
        ]
        scenarios["random_F"] = [
            (f"seed={s}", _with_F(plant, Uncertainty("random", seed=s)), train, phi)
            for s in range(settings.F_sequences)
        ]
    window_b = view.history_len if view.history_len else math.inf
    scenarios["constant_delay"] = [
        (f"tau={t}", plant, ConstantDelay(t), phi) for t in range(0, b + 1) if t <= window_b
    ]
    if b <= window_b:
        scenarios["random_delay"] = [
            (f"Rand[1,{b}] seed={s}", plant, RandomDelay(1, b, seed=s), phi)
            for s in range(settings.schedules)
        ]
    scenarios["histories"] = [
        ("box", plant, train, _histories(plant, L, settings.histories, settings.seed)[1:])
    ]
    out: dict = {}
    designs: dict[int, dict[str, Controller]] = {}  # the comparators per design delay (see below)
    for name, cases in scenarios.items():
        progress(f"robustness: {name}")
        rows: dict[str, list[dict]] = {}
        detail = []
        for label, p, delay, h in cases:
            case = {"case": label}
            # Both comparators are designed on the nominal plant for one constant delay: a constant
            # schedule's τ, any other schedule's bound b (AugmentedLQR.design_delay, GuaranteedCost).
            # Every F case, and every schedule with the same design delay, shares that design.
            if delay.bound not in designs:
                designs[delay.bound] = _comparators(p, delay)
            controllers = {"learned": learned, **designs[delay.bound]}
            for who, ctrl in controllers.items():
                results = _outcomes(p, ctrl, delay, h)
                rows.setdefault(who, []).extend(results)
                case[who] = _aggregate(results)
            detail.append(case)
        out[name] = {"summary": {who: _aggregate(r) for who, r in rows.items()}, "cases": detail}
    return out


# --------------------------------------------------------------------------------------------------
# the whole stage


def analyze(
    agent, settings: AnalysisSettings | None = None, out_dir: str | Path | None = None, progress=None
) -> dict:
    """The analysis record of a trained agent (module docstring); written into ``out_dir`` when given."""
    if agent.training is None:
        raise RuntimeError("nothing to analyse: the agent has not learned (call learn() or load a run)")
    s = settings or AnalysisSettings()
    say = _progress(progress, s)
    start = time.perf_counter()
    plant, view, delay = agent.plant, agent.view, agent.delay
    window = view.history_len > 0
    runs = (s.histories + 1) * agent.members  # the closed loops of the gap, each a trajectory of N steps
    affordable(runs * (plant.horizon + delay.bound + 2) * plant.n, "histories", f"{runs} closed loops")
    say("linearisation")
    taus = list(range(0, max(delay.bound, 2) + 1))
    if window:
        taus = [t for t in taus if t <= view.history_len]
    gains = None
    radius = view.columns.growth(agent, taus)  # a loop its columns make time-varying: along k
    if radius is None:
        gains = view.reads.gains(agent.action, view, plant.n, taus)  # one per delay if it reads x(k−τ)
        if gains is None:
            gains = linearize(agent.action, view, plant.n)
        radius = {"model": _radii(gains, model_matrices(agent), taus, window), "nominal": None}
        try:
            radius["nominal"] = _radii(gains, plant.nominal_linear(), taus, window)
        except (NotImplementedError, AttributeError):
            pass
    lqr_radius = {}
    for t in taus:
        lqr = AugmentedLQR(plant, ConstantDelay(t))
        lqr_radius[str(t)] = spectral_radius(lqr.Phi - lqr.Gamma @ lqr.K.numpy())
    radius["lqr_nominal"] = lqr_radius
    radius["tau"] = taus
    radius["train_tau"] = delay.tau if isinstance(delay, ConstantDelay) else None

    rob = robustness(agent, s, say)

    say("clairvoyant bound")
    L = max(max(delay.bound, 2), view.history_len) + 1
    phis = _histories(plant, L, s.histories, s.seed)
    # every history's optimisation at once, in lockstep (one batched rollout per round)
    found = clairvoyant_bounds(plant, delay, phis, restarts=s.restarts, iterations=s.iterations)
    bounds = [b.J for b in found]
    Q = plant.Q.cpu().numpy()  # c, the part of J no controller changes, per history
    fixed = [fixed_cost(b.x.numpy(), b.x_del.numpy(), b.tau, Q, plant.gamma2) for b in found]
    learned = _outcomes(plant, agent.controller, delay, phis)
    E, H1 = agent.members, phis.shape[0]
    lqr_rows = _outcomes(plant, AugmentedLQR(plant, delay), delay, phis)
    bounds, undercut = least_found(bounds, learned, lqr_rows, E, H1)

    gaps = _gaps(learned, lqr_rows, bounds, E, H1, lambda J, h: gap(J, bounds[h]))
    # the gap on the part of J a controller can change: (J − c)/(J* − c) − 1 (metrics.fixed_cost)
    gaps["controllable"] = _gaps(
        learned, lqr_rows, bounds, E, H1, lambda J, h: controllable_gap(J, bounds[h], fixed[h])
    )
    gaps["fixed_cost"] = {"phi": fixed[0], "histories": fixed[1:]}
    say("writing analysis.json, analysis.png, analysis.md" if out_dir is not None else "done")
    record = {
        "run": None if agent.out_dir is None else str(agent.out_dir),
        "plant": plant.name,
        "algo": critic_view(agent.algorithm.name, agent.algorithm.view.info().get("kind")),  # dhp/window
        "train_delay": delay.label(),
        "members": E,
        "seeds": list(agent.seeds),
        "training": {
            **{
                k: agent.training.get(k)
                for k in ("status", "verdict", "iterations", "seconds")
                if k in agent.training
            },
            **member_flags(agent.training),
        },
        "linearization": {
            "lags": "x(k), x(k-tau)" if not window else f"x(k) ... x(k-{view.history_len})",
            "gains": (
                None
                if gains is None  # phase-aware: one gain per step, summarised by the growth rate
                else {str(t): [K.tolist() for K in g] for t, g in gains.items()}
                if isinstance(gains, dict)
                else [K.tolist() for K in gains]
            ),
        },
        "spectral_radius": radius,
        "robustness": rob,
        "bound": {
            "J_phi": bounds[0],
            "J_histories": bounds[1:],
            "undercut": undercut,
            "knows": plant_known(plant),
            "restarts": s.restarts,
            "on": plant_on(plant),
        },
        "gap": gaps,
        "settings": dataclasses.asdict(s),
    }
    record["seconds"] = time.perf_counter() - start
    if out_dir is not None:
        write_analysis(record, Path(out_dir))
    return record


USUALLY = "5-15 s on one core for Example 1 at these defaults, most of it the bound J*"
"""How long the analysis usually takes (measured: ``analyze run=<the Quickstart's run>``, analyze.log)."""


def _progress(progress: Callable[[str], None] | None, s: AnalysisSettings) -> Callable[[str], None]:
    """The steps' progress: none without ``progress``; with it (the app's job log), also on stderr, a
    first line of what will run and how long it usually takes
    (:class:`~dhp_torch.core.observers.StepProgress`)."""
    if progress is None:
        return lambda text: None
    steps = progress if isinstance(progress, StepProgress) else StepProgress(log=progress)
    plan = (
        f"linearisation, robustness over {s.F_values} constant F, {s.F_sequences} F(k), the constant delays "
        f"and {s.schedules} random schedules, then the clairvoyant bound J* from φ and {s.histories} "
        f"histories ({s.restarts} restarts × {s.iterations} steps each)"
    )
    steps.start("analyze", plan, USUALLY)
    return steps


def least_found(bounds: list, learned: list, lqr_rows: list, E: int, H1: int) -> tuple[list, list[int]]:
    """Each history's J* (:func:`~dhp_torch.core.metrics.least_cost` of the optimiser's and every
    member's and the LQR's J from that history), and the histories where a controller's was lower
    (0: φ)."""
    out, undercut = [], []
    for h, J in enumerate(bounds):
        rows = [*(learned[j * H1 + h] for j in range(E)), lqr_rows[h]]
        least = least_cost(J, (r["cost"] for r in rows))
        out.append(least)
        undercut += [h] if least < J else []
    return out, undercut


def _gaps(learned: list, lqr_rows: list, bounds: list, E: int, H1: int, gap_of) -> dict:
    """One reading of the gap (``gap_of(J, h)`` against history h's bound) for every member and the
    LQR, from φ (h = 0) and from each drawn history, with the median over the drawn ones."""
    gaps = {
        "phi": [gap_of(learned[j * H1]["cost"], 0) for j in range(E)],
        "histories": [[gap_of(learned[j * H1 + h]["cost"], h) for h in range(1, H1)] for j in range(E)],
        "lqr_phi": gap_of(lqr_rows[0]["cost"], 0),
        "lqr_histories": [gap_of(lqr_rows[h]["cost"], h) for h in range(1, H1)],
    }
    hist = [g for member in gaps["histories"] for g in member]
    gaps["histories_median"] = (
        _finite(float(np.median([math.inf if g is None else g for g in hist]))) if hist else None
    )
    return gaps


def write_analysis(record: dict, out_dir: Path) -> None:
    """analysis.json, analysis.png and analysis.md into ``out_dir`` (atomic writes)."""
    write_json(out_dir / ANALYSIS_FILE, record)
    save_figure(analysis_figure(record), out_dir / ANALYSIS_FIGURE)
    text = summary_markdown(record)
    atomic_write(out_dir / ANALYSIS_SUMMARY, lambda p: Path(p).write_text(text))


def analysis_figure(record: dict):
    """J per robustness case, learned (median over members) beside the LQR: one panel per scenario."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rob = record["robustness"]
    names = [k for k in rob if k != "histories"]
    fig, axes = plt.subplots(
        1, len(names), figsize=(3.2 * len(names), 3.0), squeeze=False, constrained_layout=True
    )
    for ax, name in zip(axes[0], names, strict=True):
        cases = rob[name]["cases"]
        labels = [c["case"].replace("seed=", "s").replace("tau=", "τ=") for c in cases]
        for who, marker in (("learned", "o"), ("lqr", "s"), ("guaranteed_cost", "^")):
            if who not in cases[0]:
                continue
            y = [c[who]["J_median"] if c[who]["J_median"] is not None else np.nan for c in cases]
            ax.plot(range(len(cases)), y, marker=marker, label=who.replace("_", " "))
        ax.set_xticks(range(len(cases)), labels, rotation=45, ha="right", fontsize=7)
        ax.set_title(name.replace("_", " "), fontsize=9)
        ax.set_ylabel("J (median)", fontsize=8)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"{record['plant']}, {record['algo']}: robustness", fontsize=10)
    return fig


def _pct(g: float | None) -> str:
    return "n/a" if g is None else f"{100 * g:.1f} %"


def _took(record: dict) -> str:
    """Both times, each named: ``training iterations took 9.0 s, this analysis took 46.2 s``."""
    trained = record["training"].get("seconds")
    training = "" if trained is None else f"the training's iterations took {trained:.1f} s, "
    return f"{training}this analysis took {record['seconds']:.1f} s"


def summary_markdown(record: dict) -> str:
    """A short markdown page: verdict, spectral radius, gap, robustness table."""
    r = record["spectral_radius"]
    t = str(r["train_tau"]) if r["train_tau"] is not None else str(r["tau"][-1])
    growth = r.get("kind") == "growth_rate"
    measure = (
        f"Growth rate exp(λ_max) of the phase-aware closed loop linearised at the origin along "
        f"k = 0 … {r.get('steps', 0) - 1}, at τ = {t} (< 1: the linearised loop decays over those steps):"
        if growth
        else f"Spectral radius of the delay-augmented closed loop at τ = {t} (< 1: locally stable):"
    )
    lines = [
        f"# Analysis: {record['plant']}, {record['algo']}, trained at {record['train_delay']}",
        "",
        f"Training: {record['training'].get('verdict') or record['training'].get('status')}; "
        f"{record['members']} member(s), seeds {record['seeds']}; {_took(record)}.",
        *[f"**Member {j} (seed {m['seed']}) diverged**: {m['reason']}." for j, m in diverged(record)],
        "",
        "## Stability of the linearisation at the origin",
        "",
        measure,
        f"on the identified model {', '.join(f'{v:.3f}' for v in r['model'][t])}",
    ]
    if r["nominal"] is not None:
        lines[-1] += (
            f"; on the nominal plant (F = 0, f linearised) {', '.join(f'{v:.3f}' for v in r['nominal'][t])}"
        )
    lines[-1] += f"; the nominal LQR's {r['lqr_nominal'][t]:.3f}."
    b, g = record["bound"], record["gap"]
    least = (
        "; the least J found, a controller's: the optimiser stopped above it"
        if 0 in b.get("undercut", ())
        else ""
    )
    lines += [
        "",
        "## Distance from the optimum",
        "",
        f"Clairvoyant bound J* from φ: {b['J_phi']:.4f} (it knows {b['knows']}{least}). "
        f"Gap J/J* − 1 from φ: {', '.join(_pct(x) for x in g['phi'])} (learned), {_pct(g['lqr_phi'])} (LQR); "
        f"median over {len(b['J_histories'])} histories drawn in the box and every member: "
        f"{_pct(g['histories_median'])}.",
        "",
        f"Gap on the controllable part, (J − c)/(J* − c) − 1 with c = {g['fixed_cost']['phi']:.4f} the cost "
        "no controller changes (x(0)ᵀQx(0) − γ² Σ ‖x(k−τ(k))‖² over the steps whose delayed state is "
        f"given): {', '.join(_pct(x) for x in g['controllable']['phi'])} (learned), "
        f"{_pct(g['controllable']['lqr_phi'])} (LQR); median over the histories: "
        f"{_pct(g['controllable']['histories_median'])}.",
        "",
        f"## Robustness ({record['bound'].get('on', 'true plant')}; each row beside the nominal LQR "
        "on the same draws)",
        "",
        "| scenario | controller | settled | J median | t_s median |",
        "|---|---|---|---|---|",
    ]
    for name, res in record["robustness"].items():
        for who, agg in res["summary"].items():
            J = "∞" if agg["J_median"] is None else f"{agg['J_median']:.3f}"
            ts = "n/a" if agg["t_s_median"] is None else f"{agg['t_s_median']:g}"
            row = [name.replace("_", " "), who.replace("_", " "), f"{agg['settled']}/{agg['runs']}", J, ts]
            lines.append("| " + " | ".join(row) + " |")
    lines += ["", f"![robustness]({ANALYSIS_FIGURE})", ""]
    return "\n".join(lines)


def plant_on(plant: Plant) -> str:
    """What the analysis runs on: the true plant, or for recorded data the identified model (or the
    simulator the run names)."""
    if getattr(plant, "evaluated_on", None) == "model":
        return "the identified model, not the true plant"
    if getattr(plant, "evaluated_on", None) == "simulator":
        return f"the simulator {plant.simulator_spec}"
    return "true plant"


def plant_known(plant: Plant) -> str:
    """What the clairvoyant bound knows, said of the plant it is computed on."""
    if getattr(plant, "evaluated_on", None) == "model":
        return (
            "the identified model x(k+1) = model(x(k), x(k-tau), u(k)) of the recorded data (not the true "
            "plant, known only through its data) and the delay schedule tau(k)"
        )
    of = f"the simulator {plant.simulator_spec}" if getattr(plant, "simulator", None) else "the true plant"
    return f"{of}: A, Ad, B, H, E, F(k), f and the delay schedule tau(k)"


def member_flags(training: Mapping) -> dict:
    """An ensemble's members (seed, status, reason) and ``diverged_members``: the indices that diverged."""
    members = training.get("members") or []
    if not members:
        return {}
    keep = ("seed", "status", "diverged", "reason")
    rows = [{k: m.get(k) for k in keep} for m in members]
    return {"members": rows, "diverged_members": [j for j, m in enumerate(rows) if m["diverged"]]}


def diverged(record: Mapping) -> list[tuple[int, dict]]:
    """(index, member) of each member of an analysis record whose training diverged."""
    members = record["training"].get("members") or []
    return [(j, members[j]) for j in record["training"].get("diverged_members", [])]


def check_run_dir(run: object) -> Path:
    """The run directory of ``analyze run=…``: it must hold a trained run."""
    if run is None or str(run) in ("", "???"):
        raise ConfigError(
            "run", "set it to a training run directory: python -m dhp_torch.analyze run=<run_dir>"
        )
    path = Path(str(run))
    if not (path / "networks.pt").is_file():
        raise ConfigError("run", f"{path} holds no trained run (networks.pt)")
    return path
