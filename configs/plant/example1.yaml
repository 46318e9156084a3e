# Example 1 of the paper (Section 5.1): a typical second-order case, F(k) = cos(k), f = 0.
_target_: dhp_torch.plants.DelayedLinearPlant
name: example1
A: [[0.0, 1.0], [-1.0, 1.0]]
Ad: [[0.3, 0.2], [0.2, 0.3]]
B: [[0.0], [1.0]]
H: [[0.1, 0.0, 0.1], [0.0, 1.0, 0.0]]
E1: [[1.0, 1.0], [0.0, 0.0], [0.0, 0.0]]
E2: [[0.0], [1.0], [0.0]]
Ed: [[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]]
uncertainty: {kind: cos, value: 1.0, seed: 0}   # cos | sin | zero | constant | random
f: zero                  # the paper gives no f; a name or 'package.module:function'
x0: [1.0, -1.0]
history: null            # null: φ(s) = x0 for −b ≤ s ≤ 0; else a list of states, oldest first
horizon: 100
Q: [[1.0, 0.0], [0.0, 1.0]]
R: [[1.0]]
gamma2: 0.1
box: {x: 1.5, u: 2.0}    # operating box half-widths for identification / training samples
