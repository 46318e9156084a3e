# The clairvoyant bound J* as an "algorithm": nothing to train, the best open-loop inputs for the true
# plant under the evaluation delay, from the plant's φ. Same settings as controller=clairvoyant.
defaults:
  - /controller@_here_: clairvoyant
  - _self_
