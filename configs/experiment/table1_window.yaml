# @package _global_
# Table 1 (Example 1) with the delay-window critic: DHP and HDP on z(k) = [x(k), …, x(k−5)] trained at τ = 2,
# evaluated at τ = 1…4 and Rand[1,5] (b = 5 covers every evaluation delay).
defaults:
  - override /plant: example1
  - override /hydra/launcher: joblib   # a job per core, 1 thread each (threads: null); hydra/launcher=slurm or submitit_local also work

ensemble: 5          # seeds 0 … 4 as one batched training per setting
train_cache: ${hydra:runtime.cwd}/outputs/cache
sizing: paper        # Algorithm 1 as the paper ran it: 40 iterations (the default sizes i_max from the plant)
trainer:
  progress: false
algo:
  window: 5

hydra:
  sweep:
    dir: outputs/multirun/table1/${now:%Y-%m-%d_%H-%M-%S}/table1_window
  sweeper:
    params:
      algo: dhp_window,hdp_window
      delay@eval.delay: tau1,tau2,tau3,tau4,rand1_5
