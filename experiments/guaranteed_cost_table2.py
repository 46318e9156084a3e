"""Table 2's guaranteed-cost column: the LMI controller on Example 2, τ = 1…4 and Rand[4, 8].

``python experiments/guaranteed_cost_table2.py`` prints a Markdown table. The plant is Example 2 as
configured (F(k) = sin k, f = example2); the LMI is designed on its linear part and uncertainty
structure, so its bound is only guaranteed for f = 0 under a constant delay. The last columns
check it on the same run with f = 0. Rand[4, 8] is designed with d = 8 for the bound; under a
time-varying delay the bound is reported but not guaranteed (see the module docstring of
:mod:`dhp_torch.algorithms.guaranteed_cost`).
"""

from __future__ import annotations

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from dhp_torch.algorithms.guaranteed_cost import GuaranteedCost
from dhp_torch.config import CONFIG_DIR
from dhp_torch.core.paper import PAPER
from dhp_torch.dynamics.delays import ConstantDelay, DelaySchedule, RandomDelay
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.plants import Plant, build_plant


def example2(*overrides: str) -> Plant:
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=["plant=example2", *overrides])
    return build_plant(cfg.plant)


def schedules() -> dict[str, tuple[DelaySchedule, int]]:
    """label → (evaluation delay, d of the bound)."""
    rows = {f"τ={tau}": (ConstantDelay(tau), tau) for tau in (1, 2, 3, 4)}
    rows["Rand[4,8]"] = (RandomDelay(4, 8, seed=0), 8)
    return rows


def fmt(value: float | None, spec: str) -> str:
    return "—" if value is None else format(value, spec)


def main() -> None:
    plant, linear = example2(), example2("plant.f=zero")
    print(
        f"Example 2, F(k) = {plant.F.kind} k, f = {plant.f_spec}, horizon N = {plant.horizon}; "
        f"J over k = 0 … N−1 (eq. 2). Bound: guaranteed for f = 0 and constant τ only.\n"
    )
    print(
        "| delay | K | t_s | e_ss % | J | bound | J (f = 0) | J (f = 0) ≤ bound | paper t_s | paper e_ss % |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for label, (delay, d) in schedules().items():
        ctrl = GuaranteedCost(plant, delay, tau=d)
        m = simulate(plant, ctrl, delay).metrics(plant)
        m_lin = simulate(linear, ctrl, delay).metrics(linear)
        holds = "n/a" if m_lin["cost"] is None else ("yes" if m_lin["cost"] <= ctrl.bound else "NO")
        if not isinstance(delay, ConstantDelay):
            holds += " (not guaranteed: τ(k) varies)"
        K = "[" + ", ".join(f"{k:.4f}" for k in ctrl.K[0].tolist()) + "]"
        ts_paper, ess_paper = PAPER["table2"]["guaranteed_cost"][delay.label()]
        print(
            f"| {label} | {K} | {fmt(m['settling_time'], 'g')} | {fmt(m['steady_state_error_pct'], '.3g')} "
            f"| {fmt(m['cost'], '.4f')} | {ctrl.bound:.4f} | {fmt(m_lin['cost'], '.4f')} | {holds} "
            f"| {ts_paper} | {ess_paper:g} |"
        )


if __name__ == "__main__":
    main()
