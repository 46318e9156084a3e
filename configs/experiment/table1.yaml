# @package _global_
# Table 1 (Example 1): DHP and HDP trained at τ = 2, evaluated at τ = 1…4 and Rand[1,5], 5 seeds,
# beside the exact-delay LQR. One training per (algorithm, seed), reused across the delays.
#   python -m dhp_torch.train -m experiment=table1
#   python -m dhp_torch.report outputs/multirun/table1/<date>
defaults:
  - override /plant: example1
  - override /hydra/launcher: joblib   # all cores; hydra/launcher=slurm or submitit_local also work

train_cache: ${hydra:runtime.cwd}/outputs/cache
threads: 1
trainer:
  progress: false

hydra:
  sweep:
    dir: outputs/multirun/table1/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      algo: dhp,hdp,lqr
      delay@eval.delay: tau1,tau2,tau3,tau4,rand1_5
      seed: range(5)
