# @package hydra.help
# --help of python -m dhp_torch.train: the groups this app accepts (not controller), with options.
# ${dhp_options:<group>} lists a group's options, ${dhp_names:<group>} its names alone, ${dhp_keys:<group>}
# its keys with their meanings (dhp_torch/config/cli_help.py, from dhp_torch/config/schema.py); Hydra then
# fills $-names.
app_name: python -m dhp_torch.train
header: |-
  == ${hydra.help.app_name} ==
  Train an ADP controller (DHP or HDP) for a discrete-time plant with state delay, then evaluate it
  on the true plant: identify the model network, run the critic/action iteration of Algorithm 1,
  simulate the closed loop under the evaluation delay. A classical algo (lqr, guaranteed_cost,
  output_feedback) is designed instead of trained. The run directory (outputs/train/<date>/<time>/)
  gets metrics.json, training.json, networks.pt, model.pt, trajectory.csv, PNG figures and
  TensorBoard events; the last line printed sums the run up.
footer: |-
  Every key with its default and meaning, research settings too: docs/config.md. Print the composed
  config: --cfg job (add --resolve). Sweep: -m key=a,b,... Hydra's own flags: --hydra-help.
template: |-
  ${hydra.help.header}

  == Config groups: group=option (* = selected), then the group's keys (group.key=value) ==
  plant: the plant of eq. (1) or the reactor, with x0, horizon N, cost weights Q, R, gamma2, box
  ${dhp_options:plant}
  ${dhp_keys:plant}
  delay: the training delay τ(k); delay@eval.delay=<option> evaluates under another one
  ${dhp_options:delay}
  ${dhp_keys:delay}
  algo: what to train (dhp, hdp) or design (a classical comparator)
  ${dhp_options:algo}
  ${dhp_keys:algo}
  model: identification of the model network
  ${dhp_options:model}
  ${dhp_keys:model}
  trainer: the iteration of Algorithm 1 (i_max, eps, training states, optimisers)
  ${dhp_options:trainer}
  ${dhp_keys:trainer}
  verify: each iterate's controller checked on the model (rollouts that must settle); the kept iterate
  ${dhp_options:verify}
  ${dhp_keys:verify}
  logger: TensorBoard (logger.enabled=false turns it off)
  ${dhp_options:logger}
  ${dhp_keys:logger}
  experiment: the paper's sweeps, with -m (ls configs/experiment/; experiment=<name> --help: one)
  ${dhp_names:experiment}

  == Other keys (key=value) ==
  ${dhp_top:}

  == Examples ==
  python -m dhp_torch.train plant=reactor algo=dhp
  python -m dhp_torch.train -m delay@eval.delay=tau1,tau2,tau3,tau4 train_cache=outputs/cache

  ${hydra.help.footer}
