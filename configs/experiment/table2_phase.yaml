# @package _global_
# Table 2 (Example 2), the phase-aware paper's critic (algo=dhp algo.phase=1: model, critic and action read
# the clock [cos ωk, sin ωk] with ω learnt from the identification samples, linear parts scheduled on θ = ωk,
# one harmonic: chosen among 1, 2, 3 on held-out seeds 100-104 at τ = 2 and 4, docs/research/phase.md), trained and
# evaluated at the same τ = 1…4 and under Rand[4,8]. It knows the samples with their steps k and the step k
# at run time (docs/research/phase.md). The paper's critic, not the window one: on this plant
# the window critic is the worse of the two, and its phase-aware Levenberg–Marquardt fit (3(b+1) inputs,
# about 2000 weights) takes about 25 min per training at τ = 4.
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
    dir: outputs/multirun/table2/${now:%Y-%m-%d_%H-%M-%S}/table2_phase
  sweeper:
    params:
      algo: dhp
      ++algo.phase: 1
      delay: tau1,tau2,tau3,tau4,rand4_8

