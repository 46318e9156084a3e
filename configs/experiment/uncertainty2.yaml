# @package _global_
# Example 2 with the uncertainty structure in the targets: the paper's DHP critic (algo=dhp; its window critic with
# b = 8 fails on Example 2 in every mode, see docs/uncertainty.md: add algo=dhp_window algo.window=8) trained at τ = 2
# under algo.uncertainty=none|expected|worst_case|ensemble, evaluated at τ = 1…4 and Rand[4,8]; 5 seeds each.
# The comparators (LQR, LMI) and the worst constant F row: python experiments/uncertainty.py (docs/uncertainty.md).
#   python -m dhp_torch.train -m experiment=uncertainty2
defaults:
  - override /plant: example2
  - override /hydra/launcher: joblib   # as every experiment; n_jobs: 1 below (a shared machine: one job at a time)

ensemble: 5          # seeds 0 … 4 as one batched training per setting
threads: 1           # one core per job
train_cache: ${hydra:runtime.cwd}/outputs/cache
sizing: paper        # Algorithm 1 as the paper ran it: 40 iterations (the default sizes i_max from the plant)
trainer:
  progress: false

hydra:
  launcher:
    n_jobs: 1        # one job at a time (the trainings reuse each other through train_cache)
  sweep:
    dir: outputs/multirun/uncertainty2/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      algo: dhp
      algo.uncertainty: none,expected,worst_case,ensemble
      delay@eval.delay: tau1,tau2,tau3,tau4,rand4_8
