# Deterministic periodic delay: τ(k) = a + round((b − a)(1 + sin(2πk/period + phase))/2).
_target_: dhp_torch.dynamics.delays.TimeVaryingDelay
a: 1
b: 4
period: 20
phase: 0.0
unit: steps
