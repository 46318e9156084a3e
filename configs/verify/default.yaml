# The verification stage: the learned controller checked on the identified model (never the true plant)
# after every iteration, under the training delay; the member keeps its verified iterate of least model
# cost. "converged" needs the critic to stop changing AND its controller to pass (dhp_torch/training/verify.py).
# Research and solver settings are not listed here; they keep the defaults of the code (docs/config.md,
# 'research') and are set as any key: algo.phase=3 (the apps add them to the config, Hydra's ++key=value).
enabled: true           # false: a critic that stops changing is reported "unverified"
histories: 32           # constant initial histories drawn uniformly in the operating box, besides the plant's φ
min_settled: 1.0        # the share of those rollouts (and φ's) that must settle and stay inside box_scale × the box
keep: best              # best: the verified iterate of least mean model cost over those rollouts; last: the last verified one
