# @package _global_
# Table 3 (reactor) with the delay-window critic: DHP and HDP on z(k) = [x(k), x(k−1), x(k−2)], τ = 2,
# at ρ = 0.1…0.5.
defaults:
  - override /plant: reactor
  - override /hydra/launcher: joblib   # a job per core, 1 thread each (threads: null); hydra/launcher=slurm or submitit_local also work

ensemble: 5          # seeds 0 … 4 as one batched training per setting
train_cache: ${hydra:runtime.cwd}/outputs/cache
sizing: paper        # Algorithm 1 as the paper ran it: 40 iterations (the default sizes i_max from the plant)
trainer:
  progress: false

hydra:
  sweep:
    dir: outputs/multirun/table3/${now:%Y-%m-%d_%H-%M-%S}/table3_window
  sweeper:
    params:
      algo: dhp_window,hdp_window
      plant.rho: 0.1,0.2,0.3,0.4,0.5
