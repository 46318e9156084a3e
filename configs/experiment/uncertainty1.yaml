# @package _global_
# Example 1 with the uncertainty structure in the targets: the delay-window DHP critic (b = 5) trained at τ = 2
# under algo.uncertainty=none|expected|worst_case, evaluated at τ = 1…4 and Rand[1,5]; 5 seeds each.
# The comparators (LQR, LMI) and the worst constant F row: python experiments/uncertainty.py (docs/uncertainty.md).
#   python -m dhp_torch.train -m experiment=uncertainty1
defaults:
  - override /plant: example1
  - override /algo: dhp_window

ensemble: 5          # seeds 0 … 4 as one batched training per setting
threads: 1           # one core: the sweep runs its jobs one after another (basic launcher)
train_cache: ${hydra:runtime.cwd}/outputs/cache
trainer:
  progress: false
algo:
  window: 5

hydra:
  sweep:
    dir: outputs/multirun/uncertainty1/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      algo.uncertainty: none,expected,worst_case
      delay@eval.delay: tau1,tau2,tau3,tau4,rand1_5
