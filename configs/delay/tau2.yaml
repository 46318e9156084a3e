# The paper's evaluation delay τ = 2 (Tables 1-2), for sweeps: delay@eval.delay=tau2
defaults:
  - constant
  - _self_
tau: 2
