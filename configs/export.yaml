# python -m dhp_torch.export run=<run_dir> out=<file>: the trained action network as ONNX or TorchScript,
# checked against predict(); writes only the file out (no log, no folder of its own).
defaults:
  - hydra: default
  - hydra/app_help: export
  - override hydra/job_logging: stdout
  - _self_

run: ???            # a training run directory (python -m dhp_torch.train, agent.save)
out: ???            # the file to write, e.g. policy.onnx (any folder; made if missing)
format: onnx        # onnx | torchscript
member: 0           # an ensemble's member, or all (u gets a leading member axis)
dtype: null         # float32 | float64: of obs, the weights and u; null = float32 for onnx, float64 for torchscript
check: true         # compare the written file with predict() on 256 states of the box first
unverified: false   # true: export a member whose training never passed the verification on the model
threads: null

hydra:
  run:
    dir: .
  output_subdir: null   # nothing but out is written
