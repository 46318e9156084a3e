# The critic/action iteration of Algorithm 1.
i_max: 40               # at most this many iterations
eps: 0.005              # stop when the critic change (below) is < eps
criterion: relative     # relative: RMS‖λ_{i+1} − λ_i‖ / RMS‖λ_{i+1}‖ over eval_states; absolute: the numerator
states: 2048            # training states (x(k), x(k−τ)) per iteration
state_scale: 1.0        # ... uniform in state_scale × the plant's operating box
resample: false         # false: one fixed set of training states; true: new states every iteration
batch_size: 2048        # action minibatch (2048 = full batch: deterministic steps)
action_epochs: 200      # Adam passes per iteration towards eq. (28), target recomputed every step
action_lr: 0.01
critic_optimizer: lbfgs # lbfgs: full-batch least squares to convergence; adam: epochs of minibatches
critic_max_iter: 200    # L-BFGS iterations per fit
critic_epochs: 20       # adam only
critic_lr: 0.005        # adam only
eval_states: 256        # fixed states for the change criterion
progress: true          # tqdm progress bars on the terminal
