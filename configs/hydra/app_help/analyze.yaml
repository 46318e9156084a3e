# @package hydra.help
# --help of python -m dhp_torch.analyze.
app_name: python -m dhp_torch.analyze
header: |-
  == ${hydra.help.app_name} ==
  Analyse a trained run: the action network's gains at the origin and the spectral radius of the
  delay-augmented closed loop (on the identified model and the nominal plant), robustness over F, the
  delay and initial histories beside the nominal LQR, and the gap to the clairvoyant bound J* (the best
  open-loop input sequence on the true plant). Writes analysis.json, analysis.png and analysis.md into
  the run directory.
footer: |-
  Print the composed config: --cfg job. Hydra's own flags: --hydra-help.
template: |-
  ${hydra.help.header}

  == Keys (key=value) ==
  run (required), histories, F_values, F_sequences, schedules, restarts, iterations, seed, threads

  == Examples ==
  python -m dhp_torch.analyze run=outputs/train/<date>/<time>
  python -m dhp_torch.analyze run=outputs/train/<date>/<time> histories=16 restarts=8

  ${hydra.help.footer}
