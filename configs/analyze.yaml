# python -m dhp_torch.analyze run=<run_dir>: stability, robustness and the gap to the clairvoyant bound
# of a trained run; writes analysis.json, analysis.png and analysis.md (and analyze.log) into the run.
defaults:
  - hydra: default
  - hydra/app_help: analyze
  - _self_

run: ???            # a training run directory (python -m dhp_torch.train, agent.save)
histories: 8        # initial histories drawn in the operating box (robustness, gap), besides φ
F_values: 5         # constant F evenly across [−1, 1]
F_sequences: 4      # random admissible sequences F(k) (seeds 0 …)
schedules: 3        # random delay schedules Rand[1, b] (seeds 0 …), b the training delay's bound (≥ 2)
restarts: 4         # of the clairvoyant bound's optimiser
iterations: 200     # of the clairvoyant bound's optimiser, per restart
seed: 0             # of the drawn histories
threads: null

hydra:
  run:
    dir: ${run}
  output_subdir: null   # the run directory keeps the training's .hydra/, untouched
  job_logging:
    handlers:
      file:
        delay: true         # analyze.log is made at its first line: a refused run writes nothing there
