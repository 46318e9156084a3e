# Rand[1,5] of Table 1 (Example 1), for sweeps: delay@eval.delay=rand1_5
defaults:
  - random
  - _self_
a: 1
b: 5
