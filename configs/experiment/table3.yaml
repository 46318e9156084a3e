# @package _global_
# Table 3 (reactor): DHP in the paper's view at uncertainty ρ = 0.1…0.5 (trained on the plant with that ρ,
# τ = 2), beside the output feedback of [11] and the exact-delay LQR.
#   python -m dhp_torch.train -m experiment=table3        (or: bash experiments/tables.sh table3)
defaults:
  - override /plant: reactor
  - override /hydra/launcher: joblib   # a job per core, 1 thread each (threads: null); hydra/launcher=slurm or submitit_local also work

ensemble: 5          # seeds 0 … 4 as one batched training per setting
train_cache: ${hydra:runtime.cwd}/outputs/cache
sizing: paper        # Algorithm 1 as the paper ran it: 40 iterations (the default sizes i_max from the plant)
trainer:
  progress: false

hydra:
  sweep:
    dir: outputs/multirun/table3/${now:%Y-%m-%d_%H-%M-%S}/table3
  sweeper:
    params:
      algo: dhp,hdp,output_feedback,lqr
      plant.rho: 0.1,0.2,0.3,0.4,0.5
