# @package hydra.help
# --help of python -m dhp_torch.export.
app_name: python -m dhp_torch.export
header: |-
  == ${hydra.help.app_name} ==
  Export the trained action network of a run as one file: ONNX (input obs of shape (batch, 2n) for the
  paper's view [x(k), x(k-tau)], (batch, (b+1)n) for the window view [x(k), ..., x(k-b)]; output u of
  shape (batch, m); dynamic batch) or TorchScript. The file is run on 256 states of the operating box and
  compared with predict() before it is written; only the file out is written.
footer: |-
  Print the composed config: --cfg job. Hydra's own flags: --hydra-help.
template: |-
  ${hydra.help.header}

  == Keys (key=value) ==
  run (required), out (required), format (onnx | torchscript), member (an int or all),
  dtype (float64 | float32), check (true | false), threads

  == Examples ==
  python -m dhp_torch.export run=outputs/train/<date>/<time> out=policy.onnx
  python -m dhp_torch.export run=outputs/train/<date>/<time> out=policy.pt format=torchscript
  python -m dhp_torch.export run=<ensemble run> out=members.onnx member=all dtype=float32

  ${hydra.help.footer}
