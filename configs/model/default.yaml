# Model network identification (Section 4.1), frozen afterwards. Example 1: 5-8-2.
# Research and solver settings are not listed here; they keep the defaults of the code (docs/config.md,
# 'research') and are set as any key: algo.phase=3 (the apps add them to the config, Hydra's ++key=value).
net:
  _target_: dhp_torch.models.networks.ModelNet
  hidden: 8
samples: 10000       # transitions of the true uncertain plant
iterations: 50       # Levenberg–Marquardt iterations at most (the best on validation is kept)
checkpoint: null     # a model.pt or networks.pt to reuse instead of identifying anew
