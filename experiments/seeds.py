"""Seeds study of issues 3 and 4: DHP / HDP trained at τ = 2 over several seeds, beside baselines.

    python experiments/seeds.py --algo dhp --plants example1 example2 reactor --seeds 5
    python experiments/seeds.py --algo hdp --plants example1 example2 --seeds 5

Prints, per plant, t_s, e_ss and J for every seed and their median, beside the paper's value and
this project's exact-delay LQR (Examples 1-2) or the output feedback of [11] (reactor), all on the
same true plant with the evaluation delay τ = 2 (reactor ρ = 0.1). Also the wall-clock split of a
training: identification, iterations, evaluation. Runs go to outputs/experiments/seeds/.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from hydra import compose, initialize_config_dir

from dhp_torch import evaluate, train
from dhp_torch.config import CONFIG_DIR
from dhp_torch.config.schema import paper_budget, research_overrides
from dhp_torch.core.paper import PAPER, PAPER_OF_PLANT

PAPER_ROW = {"example1": "tau=2", "example2": "tau=2", "reactor": "ρ=0.1"}
BASELINE = {"example1": "lqr", "example2": "lqr", "reactor": "output_feedback"}


def _fmt(v, spec="g") -> str:
    return "—" if v is None else format(v, spec)


def _median(values) -> float | None:
    vals = [v for v in values if v is not None]
    return statistics.median(vals) if vals else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algo", default="dhp", choices=["dhp", "hdp"])
    ap.add_argument("--plants", nargs="+", default=["example1", "example2", "reactor"])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--out", default="outputs/experiments/seeds")
    ap.add_argument("overrides", nargs="*", help="extra Hydra overrides, e.g. trainer.i_max=60")
    args = ap.parse_args()
    out = Path(args.out)
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        for plant in args.plants:
            rows = []
            for seed in range(args.seeds):
                cfg = compose(
                    "train",
                    [
                        f"plant={plant}",
                        f"algo={args.algo}",
                        f"seed={seed}",
                        "trainer.progress=false",
                        *paper_budget(args.overrides),
                        *research_overrides(args.overrides),
                    ],
                )
                t0 = time.perf_counter()
                m = train.run(cfg, out_dir=out / plant / args.algo / f"seed{seed}")
                m["wall"] = time.perf_counter() - t0
                rows.append(m)
            base_cfg = compose("evaluate", [f"plant={plant}", f"controller={BASELINE[plant]}"])
            base = evaluate.run(base_cfg, out_dir=out / plant / BASELINE[plant])
            paper = PAPER[PAPER_OF_PLANT[plant]].get(args.algo, {}).get(PAPER_ROW[plant])
            print(
                f"\n### {plant}: {args.algo} trained at τ = 2, evaluated at τ = 2"
                + (", ρ = 0.1" if plant == "reactor" else "")
            )
            print("| seed | t_s | e_ss % | J | iterations | converged | model val MSE | wall s |")
            print("|---|---|---|---|---|---|---|---|")
            for m in rows:
                tr = m["training"]
                print(
                    f"| {m['seed']} | {_fmt(m['settling_time'])} "
                    f"| {_fmt(m['steady_state_error_pct'], '.4f')} "
                    f"| {_fmt(m['cost'], '.4f')} | {tr['iterations']} | {tr['converged']} "
                    f"| {_fmt(m['model'].get('val_mse'), '.4f')} | {m['wall']:.1f} |"
                )
            med = [_median(m[k] for m in rows) for k in ("settling_time", "steady_state_error_pct", "cost")]
            settled = sum(m["settled"] for m in rows)
            print(
                f"| median ({settled}/{len(rows)} settled) | {_fmt(med[0])} | {_fmt(med[1], '.4f')} "
                f"| {_fmt(med[2], '.4f')} | | | | |"
            )
            if paper:
                print(f"| paper {args.algo.upper()} | {paper[0]} | {paper[1]} | — | | | | |")
            print(
                f"| {BASELINE[plant]} (this project) | {_fmt(base['settling_time'])} "
                f"| {_fmt(base['steady_state_error_pct'], '.4f')} | {_fmt(base['cost'], '.4f')} | | | | |"
            )
            m0 = rows[0]
            print(
                f"time of seed 0: total {m0['wall']:.1f} s = identification {m0['model']['seconds']:.1f} s"
                f" + iterations {m0['training']['seconds']:.1f} s + evaluation and artifacts "
                f"{m0['wall'] - m0['model']['seconds'] - m0['training']['seconds']:.1f} s"
            )


if __name__ == "__main__":
    main()
