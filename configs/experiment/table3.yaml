# @package _global_
# Table 3 (reactor): DHP at uncertainty ρ = 0.1…0.5 (trained on the plant with that ρ, τ = 2),
# 5 seeds, beside the output feedback of [11] and the exact-delay LQR.
#   python -m dhp_torch.train -m experiment=table3
#   python -m dhp_torch.report outputs/multirun/table3/<date>
defaults:
  - override /plant: reactor
  - override /hydra/launcher: joblib   # all cores; hydra/launcher=slurm or submitit_local also work

train_cache: ${hydra:runtime.cwd}/outputs/cache
threads: 1
trainer:
  progress: false

hydra:
  sweep:
    dir: outputs/multirun/table3/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      algo: dhp,output_feedback,lqr
      plant.rho: 0.1,0.2,0.3,0.4,0.5
      seed: range(5)
