# LQR of the delay-augmented nominal plant with multiplicative noise F(k) = f(k)·I, f independent over
# the steps: the comparator that knows what algo.uncertainty=expected knows (A, Ad, B, H, E1, E2, Ed and
# the law of f). tau: null designs for the evaluation delay (its bound b when it varies).
_target_: dhp_torch.algorithms.stochastic_lqr.StochasticLQR
tau: null
distribution: uniform    # uniform (f in [-1, 1], σ² = 1/3; alias scalar) | arcsine (f = cos θ, σ² = 1/2)
