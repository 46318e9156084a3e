# The constant delay τ chosen from recorded data (plant=from_data, DHP.from_env): the model network's
# validation error at every τ = 0 … max, the smallest τ within `tolerance` of the best one.
_target_: dhp_torch.delays.EstimatedDelay
max: 5
tolerance: 0.1           # relative: candidates within (1 + tolerance) × the best error tie
tau: null                # the estimate (filled in by the run; a number skips the estimate)
unit: steps
