# @package _global_
# Table 3 (reactor) with the uncertainty structure in the targets: DHP and HDP in the paper's view trained at
# τ = 2 under algo.uncertainty=expected, worst_case and
# ensemble (H, E learnt from the samples instead) (the table's own sweep is the paper's none), 5 seeds each.
#   python -m dhp_torch.train -m experiment=table3_uncertainty    (or: bash experiments/tables.sh table3)
defaults:
  - override /plant: reactor
  - override /hydra/launcher: joblib   # a job per core, 1 thread each (threads: null)

ensemble: 5          # seeds 0 … 4 as one batched training per setting
train_cache: ${hydra:runtime.cwd}/outputs/cache
sizing: paper        # Algorithm 1 as the paper ran it: 40 iterations (the default sizes i_max from the plant)
trainer:
  progress: false

hydra:
  sweep:
    dir: outputs/multirun/table3/${now:%Y-%m-%d_%H-%M-%S}/table3_uncertainty
  sweeper:
    params:
      algo: dhp,hdp
      algo.uncertainty: expected,worst_case,ensemble
      plant.rho: 0.1,0.2,0.3,0.4,0.5
