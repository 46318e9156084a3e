# Iterative HDP of [17]: scalar critic V̂(x), target V_{i+1} = U + V̂_i(x̂(k+1)); same action target.
_target_: dhp_torch.algorithms.hdp.HDP
state: current        # current: the paper (critic V̂(x(k))); window: critic and action see [x(k), …, x(k−b)]
window: null          # b of the window view; null = the training delay's bound
derivative: partial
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
