# Iterative DHP (Sections 3-4): critic λ̂(x) ≈ ∂V/∂x, target eq. (26); action target eq. (28).
# Research and solver settings are not listed here; they keep the defaults of the code (docs/config.md,
# 'research') and are set as any key: algo.phase=3 (the apps add them to the config, Hydra's ++key=value).
_target_: dhp_torch.algorithms.dhp.DHP
state: null           # null: sized, window where the run reads the clock of k, both (one kept) under a delay that changes or a constant τ ≥ 3, else current and the window where it does not converge (sizing=paper: current)
                      # current: the paper (critic λ̂(x(k)), action û(x(k), x(k−τ))); window: both see [x(k), …, x(k−b)]
uncertainty: null     # null: sized, ensemble where the data show a large spread of x(k+1), else none (sizing=paper: none)
                      # none: the paper (certainty equivalence); expected: targets (26)/(12), (28) averaged over F
                      # with x(k+1) = model + H F (E1 x + Ed x(k−τ) + E2 u); worst_case: F maximises V̂_i(x(k+1));
                      # ensemble: H, E unknown, averaged over a probabilistic model ensemble learnt from the samples
critic:               # F̂(X) = wᵀ tanh(vᵀX), eq. (23); Example 1: 2-8-2 (window view: 2(b+1)-8-2(b+1))
  _target_: dhp_torch.models.networks.CriticNet
  hidden: 8
  bias: true          # hidden bias + anchored output F̂(X) − F̂(0): λ̂(0) = 0 exactly
action:               # Example 1: 4-8-1
  _target_: dhp_torch.models.networks.ActionNet
  hidden: 8
  bias: true          # û(0, 0) = 0 exactly (admissibility)
