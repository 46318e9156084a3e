# Example 2 of the paper (Section 5.2): a third-order system modified from [8], F(k) = sin(k).
_target_: dhp_torch.plants.DelayedLinearPlant
name: example2
A: [[0.7, 0.0, -0.5], [0.05, 0.8, 0.0], [0.0, 0.3, 0.6]]
Ad: [[-0.2, 0.0, 0.0], [0.0, -0.1, 0.1], [0.0, 0.0, -0.2]]
B: [[0.3], [0.0], [0.6]]
H: [[0.1], [0.0], [0.2]]
E1: [[0.2, 0.0, 0.3]]
E2: [[0.4]]
Ed: [[0.0, 0.0, 0.0]]
uncertainty: {kind: sin, value: 1.0, seed: 0}
f: example2              # [x2(k−τ)·x3(k−τ), 0, x1(k−τ)·sin(x2(k−τ))]
x0: [1.0, -1.0, 1.0]
history: null
horizon: 100
Q: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
R: [[1.0]]
gamma2: 0.1
box: {x: 1.5, u: 2.0}
