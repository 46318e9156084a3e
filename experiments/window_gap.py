"""How sure is a gap between two controllers' J: both trained on the same held-out seeds, side by side.

    OMP_NUM_THREADS=1 python experiments/window_gap.py --plant example2 --delays tau3 tau4 \
        --seed 100 --ensemble 20

Trains the paper's critic (``--a``, default ``algo=dhp``) and the window critic with its tanh layer on
[x(k), x(k−τ(k))] (``--b``, default ``algo=dhp_window algo.critic.hidden_input=delayed
trainer.gn_states=2048``), each on seeds seed … seed+ensemble−1 at every delay of ``--delays`` (trained and
evaluated there), and evaluates them on the true plant. Prints per delay: success k/n of each, the median
J of each (a failed run as ∞), the difference of the medians B − A with its 95 % percentile-bootstrap
interval (scipy.stats.bootstrap, 2000 resamples, seed 0), and the two-sided Mann-Whitney p of the two
samples. The two settings draw their identification data through their own state views, so a seed does
not pair them: the samples are compared as independent.
"""

from __future__ import annotations

import argparse
import math
import shlex
import statistics

import numpy as np
from quality import summarise, train_and_evaluate
from scipy import stats

PAPER = "algo=dhp"
WINDOW = "algo=dhp_window algo.critic.hidden_input=delayed trainer.gn_states=2048"


def costs(metrics: dict) -> tuple[int, list[float]]:
    """Success count and every member's J (a failed one as ∞)."""
    rows, k, _, _ = summarise(metrics)
    return k, [c if ok else math.inf for _, _, c, ok in rows]


def gap(a: list[float], b: list[float]) -> tuple[float, float, float, float]:
    """median(b) − median(a), its 95 % bootstrap interval, and the Mann-Whitney p."""
    diff = statistics.median(b) - statistics.median(a)
    if not all(map(math.isfinite, a + b)):
        return diff, math.nan, math.nan, math.nan
    ci = stats.bootstrap(
        (np.array(b), np.array(a)),
        lambda x, y, axis: np.median(x, axis=axis) - np.median(y, axis=axis),
        n_resamples=2000,
        random_state=0,
        method="percentile",
    ).confidence_interval
    return diff, ci.low, ci.high, stats.mannwhitneyu(b, a, alternative="two-sided").pvalue


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="example2")
    ap.add_argument("--delays", nargs="+", default=["tau3", "tau4"], help="configs/delay names")
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--ensemble", type=int, default=20)
    ap.add_argument("--a", default=PAPER, help="overrides of setting A (quoted, space-separated)")
    ap.add_argument("--b", default=WINDOW, help="overrides of setting B")
    ap.add_argument("--out", default="outputs/experiments/window_gap")
    args = ap.parse_args()
    print(f"A: {args.a}\nB: {args.b}\nseeds {args.seed}…{args.seed + args.ensemble - 1}, {args.plant}\n")
    print("| delay | A success | B success | A median J | B median J | B − A [95 % CI] | Mann-Whitney p |")
    print("|---|---|---|---|---|---|---|")
    for name in args.delays:
        runs = {}
        for side in ("a", "b"):
            overrides = shlex.split(getattr(args, side))
            _, metrics = train_and_evaluate(
                args.plant, name, args.seed, args.ensemble, overrides, [name], args.out
            )
            runs[side] = costs(metrics[name])
        (ka, a), (kb, b) = runs["a"], runs["b"]
        diff, lo, hi, p = gap(a, b)
        n = args.ensemble
        print(
            f"| {name} | {ka}/{n} | {kb}/{n} | {statistics.median(a):.3f} | {statistics.median(b):.3f} | "
            f"{diff:+.3f} [{lo:+.3f}, {hi:+.3f}] | {p:.3g} |"
        )


if __name__ == "__main__":
    main()
