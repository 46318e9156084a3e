# @package _global_
# Table 2 (Example 2), the paper's critic trained at each τ = 1…4 (as table2_each's dhp row) and evaluated
# with the dual-mode law (dhp_torch/variants/terminal.py): near the origin, while ‖z(k)/box_x‖∞ < radius, eq. (28)
# against the value of the LQR of the identified model's linearisation on the whole window z(k), with
# state weight weight·Q − γ²I; the trained action elsewhere. weight = 10, radius = 0.3 were chosen on the
# held-out seeds 100-104 at τ = 4 (python experiments/terminal.py): the least median t_s within 0.5 % of
# the action's J. It knows what the action knows (the samples) and reads the τ + 1 newest states.
# Rand[4,8] is left out: the local law is an LQR of one constant τ.
defaults:
  - override /plant: example2
  - override /hydra/launcher: joblib   # a job per core, 1 thread each (threads: null)

ensemble: 5          # seeds 0 … 4 as one batched training per setting
train_cache: ${hydra:runtime.cwd}/outputs/cache
sizing: paper        # Algorithm 1 as the paper ran it: 40 iterations (the default sizes i_max from the plant)
trainer:
  progress: false
eval:
  dual_mode:
    weight: 10
    radius: 0.3

hydra:
  sweep:
    dir: outputs/multirun/table2/${now:%Y-%m-%d_%H-%M-%S}/table2_dual_mode
  sweeper:
    params:
      algo: dhp
      delay: tau1,tau2,tau3,tau4
