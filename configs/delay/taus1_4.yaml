# Several constant delays at once, τ ∈ {1, 2, 3, 4} in blocks of 64 steps: train one controller for a
# delay range (a rollout mostly sees one constant delay), e.g. delay=taus1_4 algo=dhp_window
_target_: dhp_torch.dynamics.delays.ConstantDelays
taus: [1, 2, 3, 4]
block: 64
unit: steps
