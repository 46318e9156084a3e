# The clairvoyant bound J*: the best open-loop u(0…N−1) for the true plant (its F(k), f, τ(k)) from φ.
# No feedback controller does better from that history: J/J* − 1 is a controller's gap. Computed by
# L-BFGS through the plant's own step from `restarts` starts (the LQR's inputs, u = 0, perturbations).
_target_: dhp_torch.analysis.clairvoyant.Clairvoyant
restarts: 4        # ≥ 1: the LQR's closed-loop inputs, u = 0, then seeded perturbations of them
iterations: 500    # ≥ 1: the L-BFGS iteration budget (Example 1 under Rand[1,5] needs 183)
seed: 0            # seed of the perturbed starts
settle_by: null    # an integer k_s: the best sequence that also settles by step k_s (t_s ≤ k_s); its J is the
                   # least of any controller that settles by then (J_lower in metrics.json: none is below it)
