# The exact augmented-state LQR as an "algorithm": nothing to train, designed on the nominal linear
# plant for the evaluation delay (its bound b when the delay varies). Same settings as controller=lqr.
defaults:
  - /controller@_here_: lqr
  - _self_
