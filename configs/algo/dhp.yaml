# Iterative DHP (Sections 3-4): critic λ̂(x) ≈ ∂V/∂x, target eq. (26); action target eq. (28).
_target_: dhp_torch.algorithms.dhp.DHP
state: current        # current: the paper (critic λ̂(x(k)), action û(x(k), x(k−τ))); window: both see [x(k), …, x(k−b)]
window: null          # b of the window view; null = the training delay's bound
action_delayed: false # window view: true = the action also reads x(k−τ(k)), so it knows τ(k) at run time as the
                      # paper's action does (one controller for several delays: u = K z + M x(k−τ))
start: zero           # V_0 of the iteration: zero (Algorithm 1 as printed: u_0 = 0) | lqr: the identified model's
                      # delay-augmented LQR in the linear parts (window view with linear parts; dhp_torch/warm_start.py)
derivative: partial   # partial: eq. (26) as printed (u_i fixed); total: adds the ∂u/∂x(k) path
costate: null         # what the critic learns: window (the window view's default): ∂V/∂z(k), all n(b+1) entries;
                      # current (the paper's view's default): ∂V/∂x(k), eq. (26) as printed (in the window view the
                      # critic still reads z(k)); lookahead: ∂V/∂x(k) with x(k)'s later use as the delayed state of
                      # step k+τ(k), from a τ(k)-step look-ahead of u_i on the model (uncertainty=none, partial)
uncertainty: none     # none: the paper (certainty equivalence); expected: targets (26)/(12), (28) averaged over F
                      # with x(k+1) = model + H F (E1 x + Ed x(k−τ) + E2 u); worst_case: F maximises V̂_i(x(k+1));
                      # ensemble: H, E unknown, averaged over a probabilistic model ensemble learnt from the samples
draws: 8              # expected: M values of F per training state (scalar: an M-point Gauss–Legendre rule)
distribution: scalar  # scalar: F = f·I, f uniform in [−1, 1] (the examples); arcsine: F = f·I, f = cos θ with θ
                      # uniform (the law of cos k, sin k over k, variance 1/2); diagonal: independent diagonal
                      # entries uniform in [−1, 1]; ball: random in the unit spectral ball (FᵀF ≤ I)
adversary_steps: 3    # worst_case: conditional-gradient steps of the adversary on F (from F = 0)
draw_seed: 0          # seed of the Monte Carlo draws (diagonal, ball; scalar is deterministic)
models: 5             # ensemble: K members (bootstrap resamples, each with a mean and a covariance head)
phase: 0              # ≥ 1: phase-aware (harmonics h): the model, critic and action read the clock [cos ωk, sin ωk] of a
                      # periodic F(k), their linear parts scheduled on θ = ωk up to h harmonics (needs uncertainty=none)
omega: null           # the clock's ω; null = learnt from the identification samples, which carry their step k
critic:               # F̂(X) = wᵀ tanh(vᵀX), eq. (23); Example 1: 2-8-2 (window view: 2(b+1)-8-2(b+1))
  _target_: dhp_torch.networks.CriticNet
  hidden: 8
  bias: true          # hidden bias + anchored output F̂(X) − F̂(0): λ̂(0) = 0 exactly
  init: 0.5           # initial weights uniform in [−0.5, 0.5]
  linear: false       # true: a linear part L z beside the tanh layer (from L = 0), so that λ̂ can reach the
                      # full rank of 2Pz; the window view needs it (n(b+1) outputs > hidden; dhp_window sets it)
  per_delay: false    # true (with linear): one linear part L_τ per delay of the training schedule, each
                      # continued under its own τ in the targets: one controller for a delay range
  hidden_input: window  # window: the tanh layer reads the critic's whole input; delayed (window view, with linear):
                      # it reads [x(k), x(k−τ(k))] only, the linear part the whole window (docs/research/window.md)
action:               # Example 1: 4-8-1
  _target_: dhp_torch.networks.ActionNet
  hidden: 8
  bias: true          # û(0, 0) = 0 exactly (admissibility)
  init: 0.5
  linear: false       # true: a linear gain K z beside the tanh layer (a phase-aware action always has one)
  per_delay: false    # true (with linear or phase): one gain K_τ per delay of the training schedule; the controller
                      # reads τ(k) at run time (one controller for a delay range whose τ(k) is measured)
