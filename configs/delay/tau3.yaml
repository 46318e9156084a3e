# The paper's evaluation delay τ = 3 (Tables 1-2), for sweeps: delay@eval.delay=tau3
defaults:
  - constant
  - _self_
tau: 3
