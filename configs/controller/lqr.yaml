# Exact LQR of the delay-augmented nominal linear plant, state [x(k), …, x(k−τ)].
# tau: null designs for the evaluation delay (which must then be constant).
_target_: dhp_torch.algorithms.classical.AugmentedLQR
tau: null
