# Model network identification (Section 4.1), frozen afterwards. Example 1: 5-8-2.
net:
  _target_: dhp_torch.networks.ModelNet
  hidden: 8
  bias: true
  init: 0.5
samples: 10000       # transitions of the true uncertain plant
val_fraction: 0.2    # held out for the validation error
iterations: 50       # Levenberg–Marquardt iterations at most (the best on validation is kept)
gn_samples: 2000     # samples the Gauss–Newton matrix is built from (gradient and loss: all of them)
k_max: 10000         # the step k of each sample is uniform in {0, …, k_max − 1}, so F(k) varies
checkpoint: null     # a model.pt or networks.pt to reuse instead of identifying anew
