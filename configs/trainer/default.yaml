# The critic/action iteration of Algorithm 1.
i_max: 40               # at most this many iterations
eps: 0.005              # stop when the critic change (below) is < eps
criterion: relative     # relative: RMS‖λ_{i+1} − λ_i‖ / RMS‖λ_{i+1}‖ over eval_states; absolute: the numerator
sampling: mixed         # box: x(k), x(k−τ) independent in the box; trajectory: rollouts of u_i on the model under
                        # the training delay (Algorithm 1, eqs. (10), (13)); mixed: box_fraction of box, the rest
                        # trajectory (default; measured on Tables 1-2 and on held-out seeds: docs/results.md)
states: 2048            # training states per iteration
box_fraction: 0.5       # mixed only: the share of box states
rollout_steps: 32       # trajectory/mixed: steps per rollout (⌈states/rollout_steps⌉ rollouts from φ(s) = x0 in the box)
state_scale: 1.0        # box states and initial x0 within state_scale × the plant's operating box
resample: false         # box states: false = one fixed set; true = new states every iteration
successor_scale: 2.0    # a state counts only while x̂(k+1) stays within this many times the training region
newton_steps: 3         # Newton steps per state towards the solution u_i of eq. (28)
fit_iterations: 15      # Levenberg–Marquardt iterations at most per fit (action towards u_i, critic towards (26)/(12))
gn_states: 512          # states the fits' Gauss–Newton matrices are built from (gradient and loss: all of them)
eval_states: 256        # fixed states for the change criterion
progress: null          # tqdm progress bar: null = only on a terminal, true = always, false = never
true_rollout: false     # diagnostic: true = also roll V_i(x0) out on the TRUE plant every iteration (V_true, TensorBoard
                        # diagnostic/V_true): an oracle a designer does not have; logged only, never used
