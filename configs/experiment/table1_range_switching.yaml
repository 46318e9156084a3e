# @package _global_
# Table 1 (Example 1), one controller for a switching delay that reads x(k−τ(k)): the window critic with
# the learnt uncertainty (algo.uncertainty=ensemble) trained under Rand[1,5] (a new τ(k) every step), its
# action fed [z(k), x(k−τ(k))] (algo.action_delayed=true: it knows τ(k) at run time, as the paper's action
# does), evaluated at each constant τ = 1…4 and under Rand[1,5]. Its comparators: the window critic with
# ensemble trained at each delay (experiment=table1_each_ensemble) and the range controller trained on
# τ ∈ {1, 2, 3, 4} at once (experiment=table1_range_delayed).
#   python -m dhp_torch.train -m experiment=table1_range_switching    (or: bash experiments/tables.sh table1)
defaults:
  - override /plant: example1
  - override /delay: rand1_5
  - override /hydra/launcher: joblib   # a job per core, 1 thread each (threads: null)

ensemble: 5          # seeds 0 … 4 as one batched training per setting
train_cache: ${hydra:runtime.cwd}/outputs/cache
sizing: paper        # Algorithm 1 as the paper ran it: 40 iterations (the default sizes i_max from the plant)
trainer:
  progress: false

hydra:
  sweep:
    dir: outputs/multirun/table1/${now:%Y-%m-%d_%H-%M-%S}/table1_range_switching
  sweeper:
    params:
      algo: dhp_window
      algo.uncertainty: ensemble
      ++algo.action_delayed: true
      delay@eval.delay: tau1,tau2,tau3,tau4,rand1_5
