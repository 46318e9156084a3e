# @package _global_
# Example 1 with the uncertainty structure in the targets: the delay-window DHP critic (b = 5) trained at τ = 2
# under algo.uncertainty=none|expected|worst_case|ensemble, evaluated at τ = 1…4 and Rand[1,5]; 5 seeds each.
# The comparators (LQR, LMI) and the worst constant F row: python experiments/uncertainty.py (docs/uncertainty.md).
#   python -m dhp_torch.train -m experiment=uncertainty1
defaults:
  - override /plant: example1
  - override /hydra/launcher: joblib   # as every experiment; n_jobs: 1 below (a shared machine: one job at a time)

ensemble: 5          # seeds 0 … 4 as one batched training per setting
threads: 1           # one core per job
train_cache: ${hydra:runtime.cwd}/outputs/cache
sizing: paper        # Algorithm 1 as the paper ran it: 40 iterations (the default sizes i_max from the plant)
trainer:
  progress: false
algo:
  window: 5

hydra:
  launcher:
    n_jobs: 1        # one job at a time (the trainings reuse each other through train_cache)
  sweep:
    dir: outputs/multirun/uncertainty1/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      algo: dhp_window
      algo.uncertainty: none,expected,worst_case,ensemble
      delay@eval.delay: tau1,tau2,tau3,tau4,rand1_5
