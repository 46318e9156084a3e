# @package hydra.help
# --help of python -m dhp_torch.evaluate: the groups this app accepts (no algo, model, trainer,
# logger, experiment), with options; ${dhp_options:<group>} is expanded by dhp_torch/config/cli_help.py.
app_name: python -m dhp_torch.evaluate
header: |-
  == ${hydra.help.app_name} ==
  Evaluate a controller, or the action network of a training run, in closed loop on the true plant
  for the plant's horizon under a delay schedule. The run directory (outputs/evaluate/<date>/<time>/)
  gets metrics.json (t_s, e_ss, J), trajectory.csv, states.png and, where τ(k) varies, delay.png;
  the last line printed sums the run up.
footer: |-
  Print the composed config: --cfg job (add --resolve to resolve it). Sweep: -m key=a,b,...
  Hydra's own flags and groups: --hydra-help.
template: |-
  ${hydra.help.header}

  == Config groups: group=option (* = selected) ==
  plant: the plant of eq. (1) or the reactor, with x0, horizon N, cost weights Q, R, gamma2
  ${dhp_options:plant}
  delay: the evaluation delay τ(k)
  ${dhp_options:delay}
  controller: the controller evaluated (trained: a run directory of python -m dhp_torch.train)
  ${dhp_options:controller}

  == Other keys (key=value) ==
  any field of a group, e.g. plant.rho=0.3 delay.tau=4 controller.run_dir=outputs/train/<date>/<time>
  run=<dir>: a training run evaluated from its folder alone (its own plant; delay=… and plant.x0=… may
  change; a run from data: plant=from_data plant.simulator=<plant> for a plant of equations)

  == Examples ==
  python -m dhp_torch.evaluate plant=example2 controller=lqr delay=constant delay.tau=2
  python -m dhp_torch.evaluate run=outputs/train/<date>/<time>_example1_dhp_tau2 delay=tau3

  ${hydra.help.footer}
