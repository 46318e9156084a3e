# A training run's action away from the origin; near it (‖z(k)/box_x‖∞ < radius) eq. (28) against the
# value of the LQR of the run's identified model, linearised at the origin, on z(k) = [x(k), …, x(k−τ)]
# with state weight weight·Q − γ²I, for the constant evaluation delay τ (dhp_torch/variants/terminal.py).
# controller=dual_mode controller.run_dir=outputs/train/... delay=tau4
_target_: dhp_torch.variants.terminal.dual_mode_controller
run_dir: null
weight: 1.0          # ≥ 1; 1 = the locally J-optimal law, larger = a faster tail at a small price in J
radius: 0.3          # fraction of the operating box; 0 = the trained action alone
newton_steps: 4      # Newton steps on the local problem, from −K z
