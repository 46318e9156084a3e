# Output feedback of [11] as an "algorithm" (nothing to train). Same as controller=output_feedback.
defaults:
  - /controller@_here_: output_feedback
  - _self_
