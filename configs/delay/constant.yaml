# τ(k) = tau for every k; bound b = tau. unit: steps (samples) or time (divided by the plant's dt).
_target_: dhp_torch.dynamics.delays.ConstantDelay
tau: 2
unit: steps
