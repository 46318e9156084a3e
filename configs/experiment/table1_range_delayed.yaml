# @package _global_
# Table 1 (Example 1), one controller for a range of delays that reads x(k−τ(k)): the window critic with
# the learnt uncertainty (algo.uncertainty=ensemble) trained on τ ∈ {1, 2, 3, 4} at once (delay=taus1_4),
# its action fed [z(k), x(k−τ(k))] (algo.action_delayed=true: it knows τ(k) at run time, as the paper's
# action does), evaluated at each constant τ = 1…4. Its comparator, the window critic trained at each τ
# (which knows its τ too), is experiment=table1_each_ensemble; experiment=table1_range has the range
# controllers that do not read x(k−τ(k)).
#   python -m dhp_torch.train -m experiment=table1_range_delayed      (or: bash experiments/tables.sh table1)
defaults:
  - override /plant: example1
  - override /delay: taus1_4
  - override /hydra/launcher: joblib   # a job per core, 1 thread each (threads: null)

ensemble: 5          # seeds 0 … 4 as one batched training per setting
train_cache: ${hydra:runtime.cwd}/outputs/cache
sizing: paper        # Algorithm 1 as the paper ran it: 40 iterations (the default sizes i_max from the plant)
trainer:
  progress: false

hydra:
  sweep:
    dir: outputs/multirun/table1/${now:%Y-%m-%d_%H-%M-%S}/table1_range_delayed
  sweeper:
    params:
      algo: dhp_window
      algo.uncertainty: ensemble
      ++algo.action_delayed: true
      delay@eval.delay: tau1,tau2,tau3,tau4
