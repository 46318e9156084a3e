# @package _global_
# Table 1 (Example 1), one controller for a range of measured delays, scheduled on τ(k): the phase-aware
# window controller (algo.phase=3) trained on τ ∈ {1, 2, 3, 4} at once (delay=taus1_4), its critic with a
# linear part per delay (algo.critic.per_delay) and its action with a gain per delay that reads τ(k) at run
# time (algo.action.per_delay) beside x(k−τ(k)) (algo.action_delayed), evaluated at each constant τ = 1…4
# (its window, b = 4, cannot serve Rand[1,5]). It knows what experiment=table1_phase knows (the samples with
# their steps k, k at run time) and τ(k) at run time; its comparator is that sweep, the phase-aware
# controller trained at each τ (docs/research/delay_range.md).
#   python -m dhp_torch.train -m experiment=table1_range_scheduled      (or: bash experiments/tables.sh table1)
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
    dir: outputs/multirun/table1/${now:%Y-%m-%d_%H-%M-%S}/table1_range_scheduled
  sweeper:
    params:
      algo: dhp_window
      ++algo.phase: 3
      ++algo.action_delayed: true
      ++algo.critic.per_delay: true
      ++algo.action.per_delay: true
      delay@eval.delay: tau1,tau2,tau3,tau4
