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
- **the optimality gap**: J / J* − 1 against the clairvoyant bound J* (:mod:`dhp_torch.analysis.bound`), the
best
  open-loop input sequence on the true plant with its true F(k), f and τ(k), from φ and from the sampled
  histories. No controller can do better from those histories on that plant. Beside it (``gap.controllable``)
  the gap on the part of J a controller can change, (J − c)/(J* − c) − 1, c the cost no controller
  changes (``gap.fixed_cost``, :func:`~dhp_torch.core.metrics.fixed_cost`).

A plant known only from recorded data has no true plant here: its numbers are on the identified model
(or on the simulator it names), and the record says so (``bound.on``, ``bound.knows``). An ensemble's
diverged members are listed (``training.diverged_members``) and flagged in the summary.

:func:`analyze` returns the JSON-ready record that ``python -m dhp_torch.analyze run=<run_dir>`` writes
as analysis.json (keys ``linearization``, ``spectral_radius``, ``robustness``, ``bound``, ``gap``), with
its figure and a markdown summary beside it.
"""

from __future__ import annotations

import numpy as np
import torch

from dhp_torch.config import ConfigError, integer, one_of
from dhp_torch.config.settings.analysis import AnalysisSettings
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.models.networks import at_delay
from dhp_torch.plants.model import ModelPlant

ANALYSIS_FILE = "analysis.json"
ANALYSIS_FIGURE = "analysis.png"
ANALYSIS_SUMMARY = "analysis.md"

__all__ = [
    "AnalysisSettings",
    "agent_closed_loop",
    "closed_loop",
    "closed_loop_system",
    "linearize",
    "loop_transfer",
    "spectral_radius",
]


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
    appended to the input (:meth:`~dhp_torch.dynamics.state.StateView.clocked`); u is differentiated with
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
    if view.phase:  # the default where F(k) has a period: u and the model read the clock of k
        problem = (
            f"a phase-aware controller (algo.phase={view.phase}) makes a loop that varies with k: it has no "
            "time-invariant linearisation (analyze gives its growth rate; algo.phase=0 trains one that has)"
        )
        raise ConfigError("algo.phase", problem)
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
