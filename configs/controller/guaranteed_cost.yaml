# Guaranteed-cost state feedback u = K x(k), the Table 2 comparator of [8]: a delay-independent LMI
# for eq. (1)'s linear part with norm-bounded uncertainty (f ignored); needs H, E1, E2, Ed.
# tau: null puts the evaluation delay's bound b into the cost bound (τ for a constant delay).
_target_: dhp_torch.algorithms.guaranteed_cost.GuaranteedCost
tau: null
solver: CLARABEL         # CLARABEL (falls back to SCS if not installed) | SCS
