# @package _global_
# Table 2 (Example 2): DHP and HDP trained at τ = 2, evaluated at τ = 1…4 and Rand[4,8], 5 seeds,
# beside the guaranteed-cost controller and the exact-delay LQR.
#   python -m dhp_torch.train -m experiment=table2
#   python -m dhp_torch.report outputs/multirun/table2/<date>
defaults:
  - override /plant: example2
  - override /hydra/launcher: joblib   # all cores; hydra/launcher=slurm or submitit_local also work

train_cache: ${hydra:runtime.cwd}/outputs/cache
threads: 1
trainer:
  progress: false

hydra:
  sweep:
    dir: outputs/multirun/table2/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      algo: dhp,hdp,guaranteed_cost,lqr
      delay@eval.delay: tau1,tau2,tau3,tau4,rand4_8
      seed: range(5)
