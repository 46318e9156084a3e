# Rand[a, b]: an independent uniform integer in [a, b] each step, from a seeded generator.
_target_: dhp_torch.dynamics.delays.RandomDelay
a: 1
b: 5
seed: 0
unit: steps
