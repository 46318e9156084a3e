# The guaranteed-cost LMI controller as an "algorithm" (nothing to train). Same as controller=guaranteed_cost.
defaults:
  - /controller@_here_: guaranteed_cost
  - _self_
