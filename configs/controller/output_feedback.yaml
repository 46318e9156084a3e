# Output feedback of [11]: u = −F·x[outputs] + v with v = 0 (the reactor: F = 4 on x1).
_target_: dhp_torch.algorithms.classical.OutputFeedback
F: 4.0
outputs: [0]
