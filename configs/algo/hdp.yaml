# Iterative HDP of [17]: scalar critic V̂(x), target V_{i+1} = U + V̂_i(x̂(k+1)); same action target.
_target_: dhp_torch.algorithms.hdp.HDP
state: current        # current: the paper (critic V̂(x(k))); window: critic and action see [x(k), …, x(k−b)]
window: null          # b of the window view; null = the training delay's bound
action_delayed: false # window view: true = the action also reads x(k−τ(k)), so it knows τ(k) at run time as the
                      # paper's action does (one controller for several delays: u = K z + M x(k−τ))
derivative: partial
uncertainty: none     # none: the paper (certainty equivalence); expected: targets (26)/(12), (28) averaged over F
                      # with x(k+1) = model + H F (E1 x + Ed x(k−τ) + E2 u); worst_case: F maximises V̂_i(x(k+1));
                      # ensemble: H, E unknown, averaged over a probabilistic model ensemble learnt from the samples
draws: 8              # expected: M values of F per training state (scalar: an M-point Gauss–Legendre rule)
distribution: scalar  # scalar: F = f·I, f uniform in [−1, 1] (the examples); arcsine: F = f·I, f = cos θ with θ
                      # uniform (the law of cos k, sin k over k, variance 1/2); diagonal: independent diagonal
                      # entries uniform in [−1, 1]; ball: random in the unit spectral ball (FᵀF ≤ I)
adversary_steps: 3    # worst_case: conditional-gradient steps of the adversary on F (from F = 0)
draw_seed: 0          # seed of the Monte Carlo draws (diagonal, ball; scalar is deterministic)
models: 5             # ensemble: K members (bootstrap resamples, each with a mean and a covariance head)
phase: 0              # ≥ 1: phase-aware (harmonics h): the model, critic and action read the clock [cos ωk, sin ωk] of a
                      # periodic F(k), their linear parts scheduled on θ = ωk up to h harmonics (needs uncertainty=none)
omega: null           # the clock's ω; null = learnt from the identification samples, which carry their step k
offset: true          # a free output constant in the critic fit, dropped next iteration (relative value iteration)
critic:
  _target_: dhp_torch.networks.CriticNet
  hidden: 8
  bias: true          # needed: V = xᵀPx is even, the bias-free eq. (23) is odd
  init: 0.5
action:
  _target_: dhp_torch.networks.ActionNet
  hidden: 8
  bias: true
  init: 0.5
