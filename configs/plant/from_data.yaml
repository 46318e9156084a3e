# A plant known only from recorded trajectories, plant.data=<a CSV, Parquet or NPZ file>.
# One row per step: episode, k, x1 … xn, u1 … um (an episode's last row may have no input); n, m from the
# data; evaluated on the identified model unless plant.simulator names a plant of equations.
# python -m dhp_torch.train plant=from_data plant.data=run.csv delay=estimate delay.max=5
_target_: dhp_torch.plants.DataPlant
name: from_data
data: null               # required: the file (absolute or relative to the working directory)
columns: {episode: episode, k: k, state: null, input: null}   # null: every x<i> / u<i> column
x0: null                 # x(0) of the evaluation; null: the first state of the first episode
history: null            # null: φ(s) = x0; else a list of states, oldest first
horizon: 100
Q: null                  # null: the identity I_n (n from the data)
R: null                  # null: I_m
gamma2: 0.1
box: {x: null, u: null}   # half-widths; null: the data's range (per state max |x|, per input max |u|)
simulator: null          # evaluate on a plant of equations: a configs/plant/ name or 'module:function'
