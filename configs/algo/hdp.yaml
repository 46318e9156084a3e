# Iterative HDP of [17]: scalar critic V̂(x), target V_{i+1} = U + V̂_i(x̂(k+1)); same action target.
# Research and solver settings are not listed here; they keep the defaults of the code (docs/config.md,
# 'research') and are set as any key: algo.phase=3 (the apps add them to the config, Hydra's ++key=value).
_target_: dhp_torch.algorithms.hdp.HDP
state: current        # current: the paper (critic V̂(x(k))); window: critic and action see [x(k), …, x(k−b)]
uncertainty: none     # none: the paper (certainty equivalence); expected: targets (26)/(12), (28) averaged over F
                      # with x(k+1) = model + H F (E1 x + Ed x(k−τ) + E2 u); worst_case: F maximises V̂_i(x(k+1));
                      # ensemble: H, E unknown, averaged over a probabilistic model ensemble learnt from the samples
offset: true          # a free output constant in the critic fit, dropped next iteration (relative value iteration)
critic:
  _target_: dhp_torch.models.networks.CriticNet
  hidden: 8
  bias: true          # needed: V = xᵀPx is even, the bias-free eq. (23) is odd
action:
  _target_: dhp_torch.models.networks.ActionNet
  hidden: 8
  bias: true
