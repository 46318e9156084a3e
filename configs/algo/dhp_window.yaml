# DHP in the delay-window view: critic and action both see z(k) = [x(k), …, x(k−b)] (algo.state=window).
defaults:
  - dhp
  - _self_
state: window
critic:
  linear: true        # a linear part beside the tanh layer: λ = 2Pz of the window has rank up to n(b+1) > hidden = 8
                      # (measured, seeds 100-104, Example 2 τ = 3: J 17.52 → 14.80, t_s 21 → 15; experiments/quality.py)
