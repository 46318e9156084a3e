# python -m dhp_torch.evaluate plant=example2 controller=lqr delay=constant delay.tau=2
defaults:
  - plant: example1
  - delay: constant
  - controller: lqr
  - hydra: default
  - _self_
