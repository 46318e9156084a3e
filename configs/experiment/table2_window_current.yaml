# @package _global_
# Table 2 (Example 2), the window critic of ∂V/∂x(k) trained at each τ = 1…4 (algo.costate=current): it
# reads the window z(k), as table2_window_delayed's does (tanh layer on [x(k), x(k−τ(k))], linear part on
# z(k), trainer.gn_states=2048), but learns the costate of x(k) alone, towards eq. (26) as printed. Chosen
# on the held-out seeds 100-104 and checked on 100-119 (experiments/quality.py, window_gap.py), never on
# these. Under Rand[4,8] the critic at z(k+1) reads x(k+1−τ(k)): the delay is taken to stay τ(k) for a step.
defaults:
  - override /plant: example2
  - override /hydra/launcher: joblib   # a job per core, 1 thread each (threads: null)

ensemble: 5          # seeds 0 … 4 as one batched training per setting
train_cache: ${hydra:runtime.cwd}/outputs/cache
sizing: paper        # Algorithm 1 as the paper ran it: 40 iterations (the default sizes i_max from the plant)
trainer:
  progress: false

hydra:
  sweep:
    dir: outputs/multirun/table2/${now:%Y-%m-%d_%H-%M-%S}/table2_window_current
  sweeper:
    params:
      algo: dhp_window
      ++algo.costate: current
      ++algo.critic.hidden_input: delayed
      ++trainer.gn_states: 2048
      delay: tau1,tau2,tau3,tau4,rand4_8
