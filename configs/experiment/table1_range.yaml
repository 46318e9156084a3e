# @package _global_
# Table 1 (Example 1), one controller for a range of delays: the window critic trained on the constant
# delays τ ∈ {1, 2, 3, 4} at once (delay=taus1_4; the verification rolls every history out at each of
# them), with and without the learnt uncertainty (algo.uncertainty=ensemble) and the critic's linear
# part per delay (algo.critic.per_delay), evaluated at each constant τ = 1…4. Its comparator, the
# window critic trained at each τ with the same knowledge, is experiment=table1_each_ensemble.
#   python -m dhp_torch.train -m experiment=table1_range      (or: bash experiments/tables.sh table1)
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
    dir: outputs/multirun/table1/${now:%Y-%m-%d_%H-%M-%S}/table1_range
  sweeper:
    params:
      algo: dhp_window
      algo.uncertainty: none,ensemble
      ++algo.critic.per_delay: false,true
      delay@eval.delay: tau1,tau2,tau3,tau4
