# The constant delay chosen from recorded data by the model network's validation error over τ = 0 … max.
# plant=from_data or DHP.from_env only; the smallest τ within `tolerance` of the best error is used.
_target_: dhp_torch.dynamics.delays.EstimatedDelay
max: 5
tolerance: 0.1           # relative: candidates within (1 + tolerance) × the best error tie
tau: null                # the estimate (filled in by the run; a number skips the estimate)
unit: steps
