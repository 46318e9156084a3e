# @package _global_
# Table 1 (Example 1), the window critic planning with the learnt uncertainty (algo.uncertainty=ensemble:
# samples of the plant only, no H, E) trained and evaluated at the same τ = 1…4 and under Rand[1,5]: the
# best mode without an oracle prior at each delay, and the comparator of the range controllers
# (experiment=table1_range).
defaults:
  - override /plant: example1
  - override /hydra/launcher: joblib   # a job per core, 1 thread each (threads: null)

ensemble: 5          # seeds 0 … 4 as one batched training per setting
train_cache: ${hydra:runtime.cwd}/outputs/cache
sizing: paper        # Algorithm 1 as the paper ran it: 40 iterations (the default sizes i_max from the plant)
trainer:
  progress: false

hydra:
  sweep:
    dir: outputs/multirun/table1/${now:%Y-%m-%d_%H-%M-%S}/table1_each_ensemble
  sweeper:
    params:
      algo: dhp_window
      algo.uncertainty: ensemble
      delay: tau1,tau2,tau3,tau4,rand1_5
