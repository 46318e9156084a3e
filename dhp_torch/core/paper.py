"""The paper's own results, the numbers this project's tables are set beside (its Tables 1-3).

Tables 1 (Example 1), 2 (Example 2) and 3 (reactor): (t_s, e_ss %) of the paper's single run per
row, keyed by table, controller and row label; FAILED where the paper reports no settling within
the horizon (Remark 3: DHP "cannot succeed in each simulation").
"""

from __future__ import annotations

FAILED = "—"
"""The paper's notation for "cannot stabilize within the horizon"."""

PAPER: dict[str, dict[str, dict[str, tuple[float | str, float | None]]]] = {
    "table1": {
        "dhp": {"tau=1": (20, 0.0), "tau=2": (24, 0.0), "Rand[1,5]": (63, 0.37)},
        "hdp": {"tau=1": (31, 0.0), "tau=2": (40, 0.0), "Rand[1,5]": (FAILED, None)},
    },
    "table2": {
        "dhp": {"tau=1": (12, 0.0), "tau=2": (14, 0.0), "tau=3": (18, 0.0), "tau=4": (21, 0.0),
                "Rand[4,8]": (57, 0.56)},
        "hdp": {"tau=1": (13, 0.0), "tau=2": (21, 0.0), "tau=3": (25, 0.0), "tau=4": (41, 0.0),
                "Rand[4,8]": (FAILED, None)},
        "guaranteed_cost": {"tau=1": (15, 0.0), "tau=2": (21, 0.0), "tau=3": (26, 0.0), "tau=4": (35, 0.0),
                            "Rand[4,8]": (61, 0.67)},
    },
    "table3": {
        "dhp": {"ρ=0.1": (23, 0.0), "ρ=0.2": (31, 0.02), "ρ=0.3": (93, 0.13), "ρ=0.4": (118, 0.30),
                "ρ=0.5": (FAILED, None)},
        "output_feedback": {"ρ=0.1": (47, 0.0), "ρ=0.2": (53, 0.08), "ρ=0.3": (FAILED, None),
                            "ρ=0.4": (FAILED, None), "ρ=0.5": (FAILED, None)},
    },
}  # fmt: skip
PAPER_OF_PLANT = {"example1": "table1", "example2": "table2", "reactor": "table3"}
