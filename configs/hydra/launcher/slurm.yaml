# The same sweeps on a SLURM cluster: python -m dhp_torch.train -m experiment=table2 hydra/launcher=slurm
# (set partition / account for your site; every field of submitit_slurm can be overridden).
defaults:
  - submitit_slurm

timeout_min: 60
cpus_per_task: 1
mem_gb: 4
tasks_per_node: 1
nodes: 1
partition: null
array_parallelism: 64
