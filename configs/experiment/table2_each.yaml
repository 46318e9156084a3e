# @package _global_
# Table 2 (Example 2), each delay trained for: DHP and HDP in both views trained and evaluated at the same
# τ = 1…4 and under Rand[4,8].
defaults:
  - override /plant: example2
  - override /hydra/launcher: joblib   # a job per core, 1 thread each (threads: null); hydra/launcher=slurm or submitit_local also work

ensemble: 5          # seeds 0 … 4 as one batched training per setting
train_cache: ${hydra:runtime.cwd}/outputs/cache
sizing: paper        # Algorithm 1 as the paper ran it: 40 iterations (the default sizes i_max from the plant)
trainer:
  progress: false

hydra:
  sweep:
    dir: outputs/multirun/table2/${now:%Y-%m-%d_%H-%M-%S}/table2_each
  sweeper:
    params:
      algo: dhp,dhp_window,hdp,hdp_window
      delay: tau1,tau2,tau3,tau4,rand4_8
