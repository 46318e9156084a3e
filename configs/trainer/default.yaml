# The critic/action iteration of Algorithm 1.
# Research and solver settings are not listed here; they keep the defaults of the code (docs/config.md,
# 'research') and are set as any key: algo.phase=3 (the apps add them to the config, Hydra's ++key=value).
i_max: null             # at most this many iterations; null: sized from the plant, max(40, 2 × the settling
                        # time of its least-squares linear model's LQR from φ); the paper's examples: 40
eps: 0.005              # stop when the critic change (below) is < eps
sampling: mixed         # box: x(k), x(k−τ) independent in the box; trajectory: rollouts of u_i on the model under
                        # the training delay (Algorithm 1, eqs. (10), (13)); mixed: box_fraction of box, the rest
                        # trajectory (default; measured on Tables 1-2 and on held-out seeds: docs/results.md)
states: 2048            # training states per iteration
progress: null          # tqdm progress bar: null = only on a terminal, true = always, false = never
