"""One compact table per report: rows the controllers, columns the evaluation delay (or ρ), each cell
"success k/n · J median over all runs (a failure as ∞) · gap to the clairvoyant bound J*".

    python experiments/summary.py outputs/multirun/table1/<date>/report/table.csv

Prints markdown; the numbers are the report's own (table.csv), regrouped for a screen.
"""

from __future__ import annotations

import math
import sys

import pandas as pd

LABELS = [  # (label, selector on table.csv rows)
    ("DHP, paper's critic, trained at τ=2", dict(algo="dhp", uncertainty="(default)", experiment="table1")),
    ("DHP, paper's critic, trained at each", dict(algo="dhp", uncertainty="(default)", experiment="each")),
    ("DHP, window, trained at τ=2", dict(algo="dhp_window", uncertainty="(default)", experiment="window")),
    ("DHP, window, trained at each", dict(algo="dhp_window", uncertainty="(default)", experiment="each")),
    (
        "DHP, window, tanh layer on [x(k), x(k−τ)] (`algo.critic.hidden_input=delayed`), trained at each",
        dict(algo="dhp_window", uncertainty="(default)", experiment="window_delayed"),
    ),
    (
        "DHP, window, the same learning ∂V/∂x(k) alone (`algo.costate=current`), trained at each",
        dict(algo="dhp_window", uncertainty="(default)", experiment="window_current"),
    ),
    ("HDP, paper's critic, trained at τ=2", dict(algo="hdp", uncertainty="(default)", experiment="table1")),
    ("HDP, window, trained at each", dict(algo="hdp_window", uncertainty="(default)", experiment="each")),
    ("DHP, `uncertainty=ensemble` (samples only)", dict(algo="dhp", uncertainty="ensemble")),
    (
        "DHP, window, `ensemble`, trained at each",
        dict(algo="dhp_window", uncertainty="ensemble", experiment="each_ensemble"),
    ),
    (
        "DHP, paper's critic, `phase=1`, trained at each (samples with their step k + k at run time)",
        dict(algo="dhp", uncertainty="(default)", experiment="phase"),
    ),
    (
        "DHP, paper's critic, trained at each, with the dual-mode law near the origin (`eval.dual_mode`)",
        dict(algo="dhp", uncertainty="(default)", experiment="dual_mode"),
    ),
    (
        "DHP, window, `phase=3`, trained at each (samples with their step k + k at run time)",
        dict(algo="dhp_window", uncertainty="(default)", experiment="phase"),
    ),
    (
        "DHP, window, one controller for τ ∈ {1,…,4}",
        dict(algo="dhp_window", uncertainty="none", experiment="range", per_delay=False),
    ),
    (
        "… with `ensemble`",
        dict(algo="dhp_window", uncertainty="ensemble", experiment="range", per_delay=False),
    ),
    (
        "… with `per_delay`",
        dict(algo="dhp_window", uncertainty="none", experiment="range", per_delay=True),
    ),
    (
        "… with `per_delay` and `ensemble`",
        dict(algo="dhp_window", uncertainty="ensemble", experiment="range", per_delay=True),
    ),
    (
        "… with `ensemble`, the action reading x(k−τ(k))",
        dict(algo="dhp_window", uncertainty="ensemble", experiment="range_delayed"),
    ),
    (
        "… the same, trained under Rand[1,5]",
        dict(algo="dhp_window", uncertainty="ensemble", experiment="range_switching"),
    ),
    (
        "… scheduled on τ(k): `phase=3`, a gain and a critic part per delay (+ k and τ(k) at run time)",
        dict(algo="dhp_window", uncertainty="(default)", experiment="range_scheduled"),
    ),
    ("DHP, `uncertainty=expected` (H, E, uniform law)", dict(algo="dhp", uncertainty="expected")),
    ("DHP, `uncertainty=worst_case` (H, E)", dict(algo="dhp", uncertainty="worst_case")),
    (
        "stochastic LQR, uniform law (nominal + H, E + law)",
        dict(algo="stochastic_lqr", distribution="uniform"),
    ),
    (
        "stochastic LQR, arcsine law (the true law: prior knowledge)",
        dict(algo="stochastic_lqr", distribution="arcsine"),
    ),
    ("exact-delay LQR (nominal A, Ad, B)", dict(algo="lqr")),
    ("guaranteed cost LMI (nominal + H, E)", dict(algo="guaranteed_cost")),
    ("output feedback u = −4 x1", dict(algo="output_feedback")),
    ("clairvoyant bound J* (knows F(k), f, τ(k))", dict(algo="clairvoyant")),
]


def _pick(
    df: pd.DataFrame, algo, uncertainty=None, experiment=None, distribution=None, per_delay=None
) -> pd.DataFrame:
    rows = df[df["algo"] == algo]
    if per_delay is not None:
        if "algo.critic.per_delay" not in df:
            return rows.iloc[0:0]
        rows = rows[rows["algo.critic.per_delay"].astype(str).str.lower() == str(per_delay).lower()]
    if uncertainty is not None and "algo.uncertainty" in df:
        rows = rows[rows["algo.uncertainty"] == uncertainty]
    if distribution is not None:
        if "algo.distribution" not in df:
            return rows.iloc[0:0]
        rows = rows[rows["algo.distribution"] == distribution]
    if experiment is not None:
        rows = rows[rows["experiment"].astype(str).str.contains(experiment)]
        if experiment == "table1":  # the paper's protocol: table1 / table2 / table3 sweep files
            rows = rows[~rows["experiment"].astype(str).str.contains("_")]
    return rows


def _cell(r) -> str:
    J = r["J_median_all"]
    J = "∞" if J is None or (isinstance(J, float) and math.isinf(J)) else f"{J:.3f}"
    gap = r.get("gap_median_all")
    gap_text = (
        ""
        if gap is None or pd.isna(gap)
        else (" (∞)" if math.isinf(gap) else f" ({100 * gap:+.{1 if abs(gap) < 0.1 else 0}f} %)")
    )
    return f"{int(r['success'])}/{int(r['n'])} · {J}{gap_text}"


def main(path: str) -> None:
    df = pd.read_csv(path)
    df["algo"] = df["algo"].astype(str)
    df["experiment"] = (
        df["experiment"].astype(str).str.replace("table2", "table1").str.replace("table3", "table1")
    )
    by = "rho" if df["rho"].notna().any() and df["rho"].nunique() > 1 else "delay"
    columns = list(dict.fromkeys(df.sort_values(by)[by].astype(str)))
    if by == "delay":
        columns = sorted(columns, key=lambda c: (not c.startswith("tau"), c))
    print("| controller | " + " | ".join(f"{by}={c}" if by == "rho" else c for c in columns) + " |")
    print("|---|" + "---|" * len(columns))
    for label, sel in LABELS:
        rows = _pick(df, **sel)
        if rows.empty:
            continue
        cells = []
        for c in columns:
            hit = rows[rows[by].astype(str) == c]
            cells.append(_cell(hit.iloc[0]) if len(hit) else "")
        print(f"| {label} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1])
