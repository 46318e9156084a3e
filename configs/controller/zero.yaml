# u(k) = 0 (open loop).
_target_: dhp_torch.algorithms.classical.ZeroController
