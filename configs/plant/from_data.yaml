# A plant known only from recorded trajectories: python -m dhp_torch.train plant=from_data plant.data=run.csv
# One row per step: episode, k, x1 … xn, u1 … um (an episode's last row may have no input); CSV, Parquet, NPZ.
_target_: dhp_torch.plants.DataPlant
name: from_data
data: ???                # the file (absolute or relative to the working directory)
columns: {episode: episode, k: k, state: null, input: null}   # null: every x<i> / u<i> column
x0: null                 # x(0) of the evaluation; null: the first state of the first episode
history: null            # null: φ(s) = x0; else a list of states, oldest first
horizon: 100
Q: null                  # null: the identity I_n (n from the data)
R: null                  # null: I_m
gamma2: 0.1
box: {}                  # {x: …, u: …} half-widths; a missing one: the data's range (max |x|, max |u|)
simulator: null          # evaluate on a plant of equations: a configs/plant/ name or 'module:function'
