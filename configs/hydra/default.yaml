# Run and sweep folders under outputs/, named by what the command line changed.
run:
  dir: outputs/${hydra.job.name}/${now:%Y-%m-%d}/${now:%H-%M-%S}
sweep:
  dir: outputs/multirun/${hydra.job.name}/${now:%Y-%m-%d}/${now:%H-%M-%S}
  subdir: ${dirname:${hydra.job.override_dirname}}
job:
  chdir: false
  config:
    override_dirname:
      kv_sep: "="
      item_sep: ","
      # keys that cannot change a result; a run directory or checkpoint does, so it names the folder
      exclude_keys: [experiment, train_cache, threads, device, resume, trainer.progress, eval.figures]
callbacks:
  # a job with a bad config writes error.json and the sweep goes on; then it exits with status 2
  config_errors:
    _target_: dhp_torch.core.sweeps.ConfigErrorSummary
# The job log (<run>/<app>.log) gets every line: identification, one line per iteration, the summary. The
# terminal gets the summary (printed on stdout) and warnings only (stderr), so a sweep's log stays small.
job_logging:
  handlers:
    console:
      level: WARNING
      stream: ext://sys.stderr
