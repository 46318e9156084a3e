# Iterative HDP of [17]: scalar critic V̂(x), target V_{i+1} = U + V̂_i(x̂(k+1)); same action target.
_target_: dhp_torch.algorithms.hdp.HDP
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
