# Iterative DHP (Sections 3-4): critic λ̂(x) ≈ ∂V/∂x, target eq. (26); action target eq. (28).
_target_: dhp_torch.algorithms.dhp.DHP
state: current        # current: the paper (critic λ̂(x(k)), action û(x(k), x(k−τ))); window: both see [x(k), …, x(k−b)]
window: null          # b of the window view; null = the training delay's bound
derivative: partial   # partial: eq. (26) as printed (u_i fixed); total: adds the ∂u/∂x(k) path
critic:               # F̂(X) = wᵀ tanh(vᵀX), eq. (23); Example 1: 2-8-2 (window view: 2(b+1)-8-2(b+1))
  _target_: dhp_torch.networks.CriticNet
  hidden: 8
  bias: true          # hidden bias + anchored output F̂(X) − F̂(0): λ̂(0) = 0 exactly
  init: 0.5           # initial weights uniform in [−0.5, 0.5]
action:               # Example 1: 4-8-1
  _target_: dhp_torch.networks.ActionNet
  hidden: 8
  bias: true          # û(0, 0) = 0 exactly (admissibility)
  init: 0.5
