"""Whether the ω search finds a period: its fit gain on plants with and without one.

    python experiments/phase_identifiable.py [--samples 300 1000 3000 10000] [--seeds 3]

For each plant (Examples 1 and 2 and the reactor with their periodic F(k); Examples 1 and 2 with i.i.d.
random F(k); Example 2 with F = 0, its nonlinear f alone; Example 1 with F = 0) and sample count, the
identification's samples of each seed are searched for ω (:func:`dhp_torch.variants.phase.estimate_omega`) and
the line gives the gain needed and, per seed, the fit gain 1 − phased_mse / blind_mse with Y where a
period counts as found (:func:`dhp_torch.variants.phase.identifiability`). A few seconds per line; one thread.
"""

from __future__ import annotations

import argparse

import torch

from dhp_torch.dynamics.builders import make_plant
from dhp_torch.models.identification import sample_transitions
from dhp_torch.variants.phase import estimate_omega

PLANTS = [
    ("example1", None),
    ("example2", None),
    ("reactor", None),
    ("example1", "random"),
    ("example2", "random"),
    ("example2", "zero"),
    ("example1", "zero"),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, nargs="+", default=[300, 1000, 3000, 10_000])
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    for N in args.samples:
        for name, kind in PLANTS:
            plant = make_plant(name, **({} if kind is None else {"uncertainty": {"kind": kind, "seed": 0}}))
            gains = []
            for seed in range(args.seeds):
                g = torch.Generator().manual_seed(seed)
                x, x_del, u, x_next, k = sample_transitions(plant, N, 10_000, g, steps=True)
                _, r = estimate_omega(k, torch.cat((x, x_del, u), -1), x_next)
                gains.append(f"{r['fit_gain']:.3f}{'Y' if r['identifiable'] else 'n'}")
            print(f"N={N} {name} F={kind or 'periodic'} needed {r['gain_needed']:.3f}: {' '.join(gains)}")


if __name__ == "__main__":
    main()
