# The paper's evaluation delay τ = 1 (Tables 1-2), for sweeps: delay@eval.delay=tau1
defaults:
  - constant
  - _self_
tau: 1
