# Rand[4,8] of Table 2 (Example 2), for sweeps: delay@eval.delay=rand4_8
defaults:
  - random
  - _self_
a: 4
b: 8
