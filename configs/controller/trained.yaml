# The action network of a training run: controller=trained controller.run_dir=outputs/train/...
_target_: dhp_torch.runs.checkpoint.trained_controller
run_dir: null
unverified: false   # true: use a training that never passed the verification on the model (refused otherwise)
