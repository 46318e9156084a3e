# The paper's evaluation delay τ = 4 (Tables 1-2), for sweeps: delay@eval.delay=tau4
defaults:
  - constant
  - _self_
tau: 4
