"""The price of one linear controller for several constant delays, on a plant's nominal linear part.

    python experiments/range_gain.py [--plant example1] [--taus 1 2 3 4]

For each τ of the list the exact-delay LQR on the window z(k) = [x(k), …, x(k−b)] (b = max τ) gives the
least box-averaged cost trace(P_τ Σ₀) of eq. (2) (Σ₀: z(0) uniform in the operating box), P_τ the
closed loop's Lyapunov solution. One gain for every τ is then searched (Adam on the smooth maximum of
the ratios cost_τ(K)/cost_τ(LQR_τ), from the LQR of the largest τ, kept stabilising at every τ), in two
structures: u = K z(k), a controller that does not know τ (``algo.state=window``), and
u = K z(k) + M x(k−τ(k)), one that reads the delayed state and so knows τ at run time
(``algo.action_delayed=true``: its gain at τ is K + M in block τ). The printed ratios say how much more
a controller that must serve every delay pays than one built for each: a local optimum of a
non-convex search (evidence, not a bound), on the nominal plant (F = 0, f = 0). One thread;
deterministic.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from dhp_torch import make_plant
from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.dynamics.builders import make_delay


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="example1")
    ap.add_argument("--taus", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--steps", type=int, default=4000)
    args = ap.parse_args()
    torch.set_num_threads(1)
    plant = make_plant(args.plant)
    A, Ad, B = (M.numpy() for M in plant.nominal_linear())
    n, m = B.shape
    b = max(args.taus)
    N = n * (b + 1)
    systems = []
    for tau in args.taus:  # the window of b+1 states with the delay entering at block τ
        Phi = np.zeros((N, N))
        Phi[:n, :n] = A
        Phi[:n, tau * n : (tau + 1) * n] += Ad
        Phi[n:, :-n] = np.eye(n * b)
        Gamma = np.zeros((N, m))
        Gamma[:n] = B
        Qz = np.zeros((N, N))
        Qz[:n, :n] = plant.Q.numpy()
        Qz[tau * n : (tau + 1) * n, tau * n : (tau + 1) * n] -= plant.gamma2 * np.eye(n)
        systems.append(tuple(torch.as_tensor(M) for M in (Phi, Gamma, Qz)))
    Sigma0 = torch.diag(torch.as_tensor(plant.box_x).repeat(b + 1) ** 2 / 3)
    R, eye = plant.R, torch.eye(N * N, dtype=torch.float64)

    def at(G: torch.Tensor, j: int) -> torch.Tensor:
        """The window gain at τ_j of G = [K] or [K, M] (M acts on x(k−τ), block τ of z)."""
        K = G[:, :N]
        if G.shape[1] == N:
            return K
        tau = args.taus[j]
        return K + torch.nn.functional.pad(G[:, N:], (tau * n, N - (tau + 1) * n))

    def cost(G: torch.Tensor, j: int) -> torch.Tensor:
        Phi, Gamma, Qz = systems[j]
        K = at(G, j)
        Acl = Phi - Gamma @ K
        P = torch.linalg.solve(eye - torch.kron(Acl.T, Acl.T), (Qz + K.T @ R @ K).reshape(-1))
        return torch.trace(P.reshape(N, N) @ Sigma0)

    def radius(G: torch.Tensor, j: int) -> float:
        Phi, Gamma, _ = systems[j]
        return float(torch.linalg.eigvals(Phi - Gamma @ at(G, j)).abs().max())

    own = []
    for tau in args.taus:
        lqr = AugmentedLQR(plant, make_delay(tau, plant))
        K = torch.zeros(m, N, dtype=torch.float64)
        K[:, : n * (tau + 1)] = torch.as_tensor(np.asarray(lqr.K))
        own.append(K)
    base = [float(cost(own[j], j)) for j in range(len(args.taus))]
    T = range(len(args.taus))
    print(f"{args.plant}, nominal, window b = {b}: the LQR designed at each τ")
    for j, tau in enumerate(args.taus):
        radii = " ".join(f"{radius(own[j], i):.3f}" for i in T)
        print(f"  LQR(τ={tau}): box cost {base[j]:.3f}; spectral radius at τ = {args.taus}: {radii}")
    for label, extra in (("u = K z (τ unknown)", 0), ("u = K z + M x(k−τ) (τ read at run time)", n)):
        K = torch.cat((own[-1], torch.zeros(m, extra, dtype=torch.float64)), 1).requires_grad_(True)
        K = search(K, cost, radius, base, T, args.steps)
        ratios = " ".join(f"{float(cost(K, i)) / base[i] - 1:+.1%}" for i in T)
        radii = " ".join(f"{radius(K, i):.3f}" for i in T)
        print(f"one gain for every τ, {label}: box cost above each τ's own LQR {ratios}; ", end="")
        print(f"spectral radius {radii}")


def search(K: torch.Tensor, cost, radius, base: list[float], T: range, steps: int) -> torch.Tensor:
    """The gain of least max_τ cost_τ/base_τ found by Adam from ``K``, among gains stabilising every τ."""
    if max(radius(K.detach(), i) for i in T) >= 1:
        raise SystemExit("the LQR of the largest τ does not stabilise every τ: no start for the search")
    optimiser = torch.optim.Adam([K], lr=3e-3)
    best = (np.inf, K.detach().clone())
    for _ in range(steps):
        if max(radius(K.detach(), i) for i in T) >= 0.995:  # keep the search among stabilising gains
            with torch.no_grad():
                K.copy_(best[1])
            for group in optimiser.param_groups:
                group["lr"] *= 0.7
            continue
        ratios = torch.stack([cost(K, i) / base[i] for i in T])
        if float(ratios.detach().max()) < best[0]:
            best = (float(ratios.detach().max()), K.detach().clone())
        optimiser.zero_grad()
        (torch.logsumexp(50 * ratios, 0) / 50).backward()
        optimiser.step()
    return best[1]


if __name__ == "__main__":
    main()
