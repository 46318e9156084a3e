# @package _global_
# Table 2 (Example 2), the window critic trained at each τ = 1…4 (as table2_each's dhp/window row) with
# its tanh layer on [x(k), x(k−τ(k))] and its linear part on the whole window (algo.critic.hidden_input=
# delayed), its fits' Gauss–Newton matrices from all 2048 training states (trainer.gn_states=2048). Both
# were chosen on the held-out seeds 100-104 (python experiments/quality.py --seed 100), never on these.
# Under Rand[4,8] the critic at z(k+1) reads x(k+1−τ(k)): the delay is taken to stay τ(k) for a step.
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
    dir: outputs/multirun/table2/${now:%Y-%m-%d_%H-%M-%S}/table2_window_delayed
  sweeper:
    params:
      algo: dhp_window
      ++algo.critic.hidden_input: delayed
      ++trainer.gn_states: 2048
      delay: tau1,tau2,tau3,tau4,rand4_8
