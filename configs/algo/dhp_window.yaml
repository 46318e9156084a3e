# DHP in the delay-window view: critic and action both see z(k) = [x(k), …, x(k−b)] (algo.state=window).
defaults:
  - dhp
  - _self_
state: window
