# python -m dhp_torch.evaluate plant=example2 controller=lqr delay=constant delay.tau=2
defaults:
  - plant: example1
  - delay: constant
  - controller: lqr
  - hydra: default
  - hydra/app_help: evaluate
  - _self_
threads: null        # torch threads, as train.yaml: null = one (never oversubscribed)
run: null            # a training run's folder: evaluate its controller on its own plant (delay=…, plant.x0=… may change)
unverified: false    # run=<dir>: true evaluates a training that never passed the verification on the model
