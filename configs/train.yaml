# python -m dhp_torch.train plant=reactor algo=dhp
# The defaults list is the architecture: plant, training delay, evaluation delay, algorithm,
# model identification, trainer, verification, logger, Hydra output folders, then an optional experiment.
defaults:
  - plant: example1
  - delay: constant          # training delay (the paper trains at τ = 2)
  - delay@eval.delay: null   # evaluation delay; null = the training delay. e.g. delay@eval.delay=random
  - algo: dhp
  - model: default
  - trainer: default
  - verify: default
  - logger: tensorboard
  - hydra: default
  - hydra/app_help: train   # --help: this app's groups and options
  - _self_
  - experiment: null

seed: 0
sizing: plant        # a plant.box and trainer.i_max not given: sized from the plant (docs/assumptions.md);
                     # paper: Algorithm 1 as Tables 1-3 run it (40 iterations, a plant without a box keeps ±1.5/±2)
ensemble: 1          # train members seed … seed+ensemble−1 in one process, as batched networks
threads: null        # torch threads: null = one per job, alone or in a sweep (fast on a busy machine; see README)
device: cpu          # cpu | cuda (every tensor on the GPU; an error on a machine without one)
train_cache: null    # a folder: reuse a training across evaluation settings (see README, Sweeps)
# eval.dual_mode='{weight: 10, radius: 0.3}' evaluates the dual-mode law instead of the action alone
# (a research setting, docs/research/dual_mode.md; configs/controller/dual_mode.yaml)
resume: false        # true: go on with the killed or interrupted training in hydra.run.dir
hydra:
  run:   # a single training's folder, also its TensorBoard run's name: <time>_<plant>_<algo>_<delay>
    dir: outputs/${hydra.job.name}/${now:%Y-%m-%d}/${now:%H-%M-%S}_${run_name:${oc.select:plant.name,plant},${hydra:runtime.choices.algo},${delay}}
