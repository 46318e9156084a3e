"""The analysis stage: what a control engineer asks of a trained controller, answered on its plant.

For a trained run (:class:`~dhp_torch.api.ADPAgent`, every member of an ensemble):

- **linearisation**: the action network's Jacobian at the origin, u ≈ K_x x(k) + K_d x(k−τ) (the paper's
  view) or u ≈ Σ_j K_j x(k−j) (the window view), and the spectral radius of the delay-augmented closed
  loop z(k+1) = (Φ + Γ K_z) z(k) for each constant delay, on the identified model's Jacobians and, where
  the plant states them, on its nominal matrices (A, Ad, B); the loop is a python-control
  ``StateSpace`` (:func:`closed_loop_system`, ``agent.linearize()``), its poles python-control's;
- **robustness**: J of eq. (2), t_s and the share of runs that settle, over constant F across the
  admissible set, random admissible sequences F(k), every constant delay up to the training bound,
  random schedules Rand[1, b] and initial histories drawn in the operating box, each beside the
  exact-delay LQR of the nominal plant (and the guaranteed-cost LMI controller where it is feasible) on
  the same draws;
- **the optimality gap**: J / J* − 1 against the clairvoyant bound J* (:mod:`dhp_torch.bound`), the best
  open-loop input sequence on the true plant with its true F(k), f and τ(k), from φ and from the sampled
  histories. No controller can do better from those histories on that plant. Beside it (``gap.controllable``)
  the gap on the part of J a controller can change, (J − c)/(J* − c) − 1, c the cost no controller
  changes (``gap.fixed_cost``, :func:`~dhp_torch.metrics.fixed_cost`).

A plant known only from recorded data has no true plant here: its numbers are on the identified model
(or on the simulator it names), and the record says so (``bound.on``, ``bound.knows``). An ensemble's
diverged members are listed (``training.diverged_members``) and flagged in the summary.

:func:`analyze` returns the JSON-ready record that ``python -m dhp_torch.analyze run=<run_dir>`` writes
as analysis.json (keys ``linearization``, ``spectral_radius``, ``robustness``, ``bound``, ``gap``), with
its figure and a markdown summary beside it.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from dhp_torch.algorithms.base import Controller
from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.algorithms.guaranteed_cost import GuaranteedCost
from dhp_torch.artifacts import atomic_write, save_figure, write_json
from dhp_torch.bound import clairvoyant_bounds
from dhp_torch.config import ConfigError, affordable, app_keys, integer, one_of, random_seed
from dhp_torch.constants import PHASE_GROWTH_STEPS
from dhp_torch.delays import ConstantDelay, DelaySchedule, RandomDelay
from dhp_torch.metrics import controllable_gap, fixed_cost, gap
from dhp_torch.networks import at_delay
from dhp_torch.observers import StepProgress
from dhp_torch.plants import Plant
from dhp_torch.plants.model import ModelPlant
from dhp_torch.plants.uncertainty import Uncertainty
from dhp_torch.simulate import simulate

ANALYSIS_FILE = "analysis.json"
ANALYSIS_FIGURE = "analysis.png"
ANALYSIS_SUMMARY = "analysis.md"

__all__ = [
    "AnalysisSettings",
    "agent_closed_loop",
    "analyze",
    "closed_loop",
    "closed_loop_system",
    "linearize",
    "loop_transfer",
    "spectral_radius",
]


@dataclass
class AnalysisSettings:
    """The settings of the analysis (``python -m dhp_torch.analyze`` keys), checked when built.

    Attributes
    ----------
    histories
        Initial histories φ(s) = x0 drawn uniformly in the operating box (robustness, gap).
    F_values
        Constant F values evenly across the admissible set [−1, 1].
    F_sequences
        Random admissible sequences F(k), independent uniform in [−1, 1] per step (seeds 0 …).
    schedules
        Random delay schedules Rand[1, b] (seeds 0 …), b the training delay's bound (at least 2).
    restarts, iterations
        Of the clairvoyant bound's optimiser (:func:`dhp_torch.bound.clairvoyant_bound`).
    seed
        Of the drawn histories.
    """

    histories: int = 8
    F_values: int = 5
    F_sequences: int = 4
    schedules: int = 3
    restarts: int = 4
    iterations: int = 200
    seed: int = 0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # the seed as torch's generators take it (0 … 2⁶⁴ − 1)
            value, name = getattr(self, f.name), f.name
            setattr(
                self, name, random_seed(value, name) if name == "seed" else integer(value, name, minimum=1)
            )

    @classmethod
    def from_config(cls, cfg: Mapping) -> AnalysisSettings:
        """From ``analyze``'s config (its settings, ``run``, ``threads``); any other key is refused."""
        names = [f.name for f in dataclasses.fields(cls)]
        keys = app_keys("analyze")
        unknown = sorted(set(cfg) - {*names, *keys, "hydra"})
        if unknown:
            raise ConfigError(unknown[0], f"is not a setting of analyze; allowed: {', '.join(keys)}")
        return cls(**{k: v for k, v in dict(cfg).items() if k in names})


# --------------------------------------------------------------------------------------------------
# linearisation and spectral radius


def linearize(action: torch.nn.Module, view, n: int, tau: int = 0) -> list[np.ndarray]:
    """The action network's gains at the origin, one ``(m, L·n)`` matrix per member.

    Columns are the lags j = 0 … L−1 of z(k) = [x(k), …, x(k−L+1)]: for the paper's view L = 2 with
    block 0 = ∂u/∂x(k) and block 1 = ∂u/∂x(k−τ) (whatever τ is); for the window view L = b + 1. A
    window action that also reads x(k−τ(k)) (``view.delayed``) has a gain for each constant delay
    ``tau``: its delayed input's gain adds to block τ (both paths are in the Jacobian); so has an action
    scheduled on the delay (``algo.action.per_delay``): its gain K_τ.
    """
    E = action.members
    L = view.history_len + 1

    def u_of(window_and_delayed: torch.Tensor) -> torch.Tensor:
        if view.history_len == 0:
            x, x_del = window_and_delayed[:, :n], window_and_delayed[:, n:]
            inputs = view.action_input(x.reshape(E, 1, 1, n), x_del.reshape(E, 1, n))
        else:
            w = window_and_delayed.reshape(E, 1, L, n)
            inputs = view.action_input(w, w[:, :, tau])
        return at_delay(action, inputs, torch.full(inputs.shape[:-1], tau)).reshape(E, -1)

    width = 2 * n if view.history_len == 0 else L * n
    zero = torch.zeros(E, width, dtype=torch.float64)
    J = torch.autograd.functional.jacobian(u_of, zero)  # (E, m, E, width)
    return [J[j, :, j].detach().numpy() for j in range(E)]


def linearize_along(
    action: torch.nn.Module, view, n: int, steps: torch.Tensor, tau: int = 0
) -> list[np.ndarray]:
    """A phase-aware action's gains at the origin at each step k of ``steps`` ``(N,)``: one
    ``(N, m, L·n)`` array per member, the columns as :func:`linearize`'s. The clock of step k is
    appended to the input (:meth:`~dhp_torch.state.StateView.clocked`); u is differentiated with
    respect to the state part only, by m backward passes over the batch of steps."""
    E, N = action.members, steps.shape[0]
    L = view.history_len + 1
    width = 2 * n if view.history_len == 0 else L * n
    z = torch.zeros(E, N, width, dtype=torch.float64, requires_grad=True)
    with torch.enable_grad():
        if view.history_len == 0:
            window = view.clocked(z[..., :n].unsqueeze(-2), steps.expand(E, N))
            inputs = view.action_input(window, z[..., n:])
        else:
            w = z.reshape(E, N, L, n)
            inputs = view.action_input(view.clocked(w, steps.expand(E, N)), w[:, :, tau])
        u = at_delay(action, inputs, torch.full(inputs.shape[:-1], tau)).reshape(E, N, -1)
        m = u.shape[-1]
        rows = [torch.autograd.grad(u[..., i].sum(), z, retain_graph=i < m - 1)[0] for i in range(m)]
    J = torch.stack(rows, dim=2)  # (E, N, m, width)
    return [J[j].detach().numpy() for j in range(E)]


def growth_rate(matrices: list[np.ndarray]) -> float:
    """exp(λ_max) of the linear time-varying loop z(k+1) = M_k z(k), k = 0 … N−1: the largest
    Lyapunov exponent from the QR recursion M_k Q_{k−1} = Q_k R_k, λ_i = (1/N) Σ_k log |R_k,ii|. Below 1
    the loop's transition Π M_k decays at that rate per step over the N steps (for a time-invariant
    M it tends to the spectral radius)."""
    Q = np.eye(matrices[0].shape[0])
    logs = np.zeros(Q.shape[0])
    for M in matrices:
        Q, R = np.linalg.qr(M @ Q)
        logs += np.log(np.maximum(np.abs(np.diag(R)), 1e-300))
    return float(np.exp(logs.max() / len(matrices)))


def phase_growth(agent, taus: list[int], steps: int) -> dict:
    """Per τ and member: :func:`growth_rate` of the phase-aware loop linearised at the origin along
    k = 0 … ``steps``−1, on each member's identified model (its Jacobians at each k's clock) and, where
    the plant states them, on the nominal (A, Ad, B) (F = 0: the clock then enters through the
    controller alone)."""
    plant, view, E = agent.plant, agent.view, agent.members
    window = view.history_len > 0
    k = torch.arange(steps)
    models = [
        ModelPlant(agent.model.member(j) if E > 1 else agent.model, plant).linear_at(k) for j in range(E)
    ]
    try:
        nominal = tuple(np.asarray(M, dtype=np.float64) for M in plant.nominal_linear())
    except (NotImplementedError, AttributeError):
        nominal = None
    out: dict = {"model": {}, "nominal": None if nominal is None else {}}
    for t in taus:
        gains = linearize_along(agent.action, view, plant.n, k, t if window else 0)
        out["model"][str(t)], nominal_t = [], []
        for j in range(E):
            A, Ad, B = (M.detach().numpy() for M in models[j])
            loop = [closed_loop(A[i], Ad[i], B[i], gains[j][i], t, window) for i in range(steps)]
            out["model"][str(t)].append(growth_rate(loop))
            if nominal is not None:
                nominal_t.append(
                    growth_rate([closed_loop(*nominal, gains[j][i], t, window) for i in range(steps)])
                )
        if nominal is not None:
            out["nominal"][str(t)] = nominal_t
    return out


def augmented(
    A: np.ndarray, Ad: np.ndarray, B: np.ndarray, K: np.ndarray, tau: int, window: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Φ, Γ, K_z) of the delay-augmented loop for a constant τ, state z = [x(k), …, x(k−L+1)].

    z(k+1) = Φ z(k) + Γ u(k) is eq. (1) with F = 0 and f linearised, u(k) = K_z z(k) the linearised
    action. ``K`` is :func:`linearize`'s ``(m, ·)`` gain: the paper's view [K_x, K_d] acts on x(k)
    and x(k−τ); the window view's K_j on x(k−j). L = max(τ, lags − 1) + 1.
    """
    n, m = B.shape
    lags = K.shape[1] // n
    L = max(tau, lags - 1 if window else 0) + 1
    Kz = np.zeros((m, L * n))
    if window:
        Kz[:, : lags * n] = K
    else:
        Kz[:, :n] += K[:, :n]
        Kz[:, tau * n : (tau + 1) * n] += K[:, n:]
    Phi = np.zeros((L * n, L * n))
    Phi[:n, :n] = A
    Phi[:n, tau * n : (tau + 1) * n] += Ad
    if L > 1:
        Phi[n:, :-n] = np.eye((L - 1) * n)
    Gamma = np.zeros((L * n, m))
    Gamma[:n] = B
    return Phi, Gamma, Kz


def closed_loop(
    A: np.ndarray, Ad: np.ndarray, B: np.ndarray, K: np.ndarray, tau: int, window: bool
) -> np.ndarray:
    """Φ + Γ K_z of the delay-augmented closed loop for a constant τ (:func:`augmented`)."""
    Phi, Gamma, Kz = augmented(A, Ad, B, K, tau, window)
    return Phi + Gamma @ Kz


def closed_loop_system(
    A: np.ndarray,
    Ad: np.ndarray,
    B: np.ndarray,
    K: np.ndarray,
    tau: int,
    window: bool,
    dt: float | bool = True,
):
    """The delay-augmented closed loop as a discrete-time ``control.StateSpace``.

    z(k+1) = (Φ + Γ K_z) z(k) + Γ d(k), y(k) = z(k): the input d is a disturbance added to the
    controller's u(k) (so u = K_z z + d reaches the plant), the output the whole augmented state
    z = [x(k), x(k−1), …, x(k−L+1)] (C = I, D = 0). Its poles are those of :func:`closed_loop`;
    ``control.step_response`` gives the response of every lag of x to a step in d, and the margins
    of the loop broken at u are those of ``-K_z (zI − Φ)⁻¹ Γ`` (:func:`loop_transfer`).
    """
    import control

    Phi, Gamma, Kz = augmented(A, Ad, B, K, tau, window)
    n, m = B.shape
    L = Phi.shape[0] // n
    states = [f"x{i + 1}(k)" if j == 0 else f"x{i + 1}(k-{j})" for j in range(L) for i in range(n)]
    return control.ss(
        Phi + Gamma @ Kz,
        Gamma,
        np.eye(L * n),
        np.zeros((L * n, m)),
        dt=dt,
        states=states,
        outputs=states,
        inputs=[f"d{j + 1}" for j in range(m)],
    )


def loop_transfer(
    A: np.ndarray,
    Ad: np.ndarray,
    B: np.ndarray,
    K: np.ndarray,
    tau: int,
    window: bool,
    dt: float | bool = True,
):
    """L(z) = −K_z (zI − Φ)⁻¹ Γ, the loop broken at the plant's input, as a ``control.StateSpace``.

    python-control's convention is negative feedback, so the controller u = K_z z enters with its
    sign flipped: det(I + L(z)) = det(zI − Φ − Γ K_z) / det(zI − Φ) vanishes exactly at the poles of
    :func:`closed_loop_system`, and ``control.margin`` (m = 1) gives the gain and phase margins.
    """
    import control

    Phi, Gamma, Kz = augmented(A, Ad, B, K, tau, window)
    return control.ss(Phi, Gamma, -Kz, np.zeros((Kz.shape[0], Gamma.shape[1])), dt=dt)


LINEARIZE_ON = ("model", "nominal")


def agent_closed_loop(
    agent, on: str = "model", tau: int | None = None, member: int = 0, loop: str = "closed"
):
    """The trained agent's delay-augmented loop at the origin, as a ``control.StateSpace``.

    Parameters
    ----------
    agent
        A trained :class:`~dhp_torch.api.ADPAgent`.
    on
        ``"model"``: the identified model network's Jacobians (∂x̂/∂x, ∂x̂/∂x_del, ∂x̂/∂u) at 0;
        ``"nominal"``: the plant's nominal (A, Ad, B) (F = 0, f linearised), where the plant states it.
    tau
        The constant delay of the loop; default the agent's training delay when it is constant.
    member
        The ensemble member (its action network and its own model network).
    loop
        ``"closed"``: :func:`closed_loop_system`; ``"open"``: :func:`loop_transfer` (for margins).

    The sample time is the plant's ``dt`` where it has one, else ``True`` (discrete, unspecified).
    """
    on = one_of(on, "on", LINEARIZE_ON)
    loop = one_of(loop, "loop", ("closed", "open"))
    plant, view, E = agent.plant, agent.view, agent.members
    member = integer(member, "member", minimum=0, maximum=E - 1)
    if tau is None:
        if not isinstance(agent.delay, ConstantDelay):
            raise ConfigError("tau", f"the training delay {agent.delay.label()} is not constant: give tau=")
        tau = agent.delay.tau
    tau = integer(tau, "tau", minimum=0)
    window = view.history_len > 0
    if window and tau > view.history_len:
        raise ConfigError("tau", f"must be ≤ {view.history_len}: the window controller sees x(k) … x(k−b)")
    if on == "model":
        model = agent.model.member(member) if agent.model.members > 1 else agent.model
        matrices = ModelPlant(model, plant).nominal_linear()
    else:
        try:
            matrices = plant.nominal_linear()
        except (NotImplementedError, AttributeError):
            raise ConfigError(
                "on", f"plant {plant.name} states no nominal (A, Ad, B); use on='model'"
            ) from None
    A, Ad, B = (np.asarray(M, dtype=np.float64) for M in matrices)
    K = linearize(agent.action, view, plant.n, tau if window else 0)[member]
    dt = plant.dt if plant.dt else True
    build = closed_loop_system if loop == "closed" else loop_transfer
    return build(A, Ad, B, K, tau, window, dt=dt)


def spectral_radius(M: np.ndarray) -> float:
    """max |pole| of the discrete-time system z(k+1) = M z(k) (python-control's poles)."""
    import control

    return _radius(control.ss(M, np.zeros((M.shape[0], 1)), np.zeros((1, M.shape[0])), 0, dt=True))


def _radii(gains: list[np.ndarray] | dict, matrices, taus: list[int], window: bool) -> dict:
    """Spectral radius per τ and member: member j's gain with ``matrices`` (A, Ad, B), or with
    ``matrices[j]`` when a list gives each member its own (its own model network). ``gains``: one
    list for every τ, or a dict with each τ's (an action that reads x(k−τ(k)))."""
    at = gains if isinstance(gains, dict) else dict.fromkeys(taus, gains)
    each = matrices if isinstance(matrices, list) else [matrices] * len(at[taus[0]])
    each = [tuple(np.asarray(M, dtype=np.float64) for M in m) for m in each]
    return {
        str(t): [_radius(closed_loop_system(*m, K, t, window)) for K, m in zip(at[t], each, strict=True)]
        for t in taus
    }


def model_matrices(agent) -> list[tuple]:
    """(A, Ad, B) of each member's identified model network at the origin (its Jacobians)."""
    model, E = agent.model, agent.members
    return [ModelPlant(model.member(j) if E > 1 else model, agent.plant).nominal_linear() for j in range(E)]


def _radius(sys) -> float:
    """max |pole| of a discrete-time ``control.StateSpace``."""
    return float(np.abs(sys.poles()).max())


# --------------------------------------------------------------------------------------------------
# robustness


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
    designs: dict[int, dict[str, Controller]] = {}  # the comparators per delay schedule (id)
    for name, cases in scenarios.items():
        progress(f"robustness: {name}")
        rows: dict[str, list[dict]] = {}
        detail = []
        for label, p, delay, h in cases:
            case = {"case": label}
            if id(delay) not in designs:  # designed on the nominal plant: every F case shares its delay's
                designs[id(delay)] = _comparators(p, delay)
            controllers = {"learned": learned, **designs[id(delay)]}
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
    if view.phase:  # a time-varying loop: its growth rate along k, no time-invariant gain
        gains = None
        radius = {**phase_growth(agent, taus, PHASE_GROWTH_STEPS), "kind": "growth_rate"}
        radius["steps"] = PHASE_GROWTH_STEPS
    else:
        gains = (  # an action that reads x(k−τ) has a gain per delay
            {t: linearize(agent.action, view, plant.n, t) for t in taus}
            if view.delayed
            else linearize(agent.action, view, plant.n)
        )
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
        "algo": agent.algorithm.name,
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


USUALLY = "10-25 s on one core for Example 1 at these defaults, most of it the bound J*"
"""How long the analysis usually takes (measured: ``analyze run=<the Quickstart's run>``, analyze.log)."""


def _progress(progress: Callable[[str], None] | None, s: AnalysisSettings) -> Callable[[str], None]:
    """The steps' progress: none without ``progress``; with it (the app's job log), also on stderr, a
    first line of what will run and how long it usually takes (:class:`~dhp_torch.observers.StepProgress`)."""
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
    lines += [
        "",
        "## Distance from the optimum",
        "",
        f"Clairvoyant bound J* from φ: {b['J_phi']:.4f} (it knows {b['knows']}). "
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
