# The multiplicative-noise LQR as an "algorithm" (nothing to train), for the evaluation delay. Same
# settings as controller=stochastic_lqr: the nominal plant, its uncertainty structure and the law of f.
defaults:
  - /controller@_here_: stochastic_lqr
  - _self_
