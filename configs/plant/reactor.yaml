# Example 3 (Section 5.3): two-stage chemical reactor with delayed recycle streams, forward Euler.
_target_: dhp_torch.plants.ReactorPlant
name: reactor
theta1: 1.0
theta2: 1.0
a1: 1.0
a2: 1.0
R1: 0.5
R2: 0.5
V1: 1.0
V2: 1.0
G: 1.0                   # feed rate: not in the paper, fixed here (docs/assumptions.md)
rho: 0.1                 # uncertainty amplitude ρ ≥ 0 (Table 3: 0.1 … 0.5)
dt: 0.05                 # Euler step; t = k·dt
x0: [1.0, -1.0]
history: null
horizon: 200
Q: [[1.0, 0.0], [0.0, 1.0]]
R: [[1.0]]
gamma2: 0.1
box: {x: 1.5, u: 10.0}
