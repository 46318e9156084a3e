# HDP in the delay-window view: critic V̂(z) and action û(z) on z(k) = [x(k), …, x(k−b)] (algo.state=window).
defaults:
  - hdp
  - _self_
state: window
