# @package _global_
# Table 1 (Example 1), the phase-aware window controller (algo.phase=3: model, critic and action read the
# clock [cos ωk, sin ωk] with ω learnt from the identification samples, linear parts scheduled on θ = ωk up to
# the third harmonic) trained and evaluated at the same τ = 1…4 and under Rand[1,5]. It knows the samples with
# their steps k and the step k at run time (docs/research/phase.md).
defaults:
  - override /plant: example1
  - override /hydra/launcher: joblib   # a job per core, 1 thread each (threads: null)

ensemble: 5          # seeds 0 … 4 as one batched training per setting
train_cache: ${hydra:runtime.cwd}/outputs/cache
sizing: paper        # Algorithm 1 as the paper ran it: 40 iterations (the default sizes i_max from the plant)
trainer:
  progress: false

hydra:
  sweep:
    dir: outputs/multirun/table1/${now:%Y-%m-%d_%H-%M-%S}/table1_phase
  sweeper:
    params:
      algo: dhp_window
      ++algo.phase: 3
      delay: tau1,tau2,tau3,tau4,rand1_5
