# SLURM through hydra-submitit-launcher: one GPU, one task per job (a DDP job is never nested in a sweep).
#   python -m ulrzoo -m +sweep=table3 scale=paper trainer=gpu hydra/launcher=ulrzoo_slurm
# Each setting reads an environment variable, with the default after the comma; or override it on the
# command line, e.g. hydra.launcher.partition=a100 hydra.launcher.timeout_min=2880.
defaults:
  - submitit_slurm
  - _self_

partition: ${oc.env:ULRZOO_SLURM_PARTITION,gpu}
account: ${oc.env:ULRZOO_SLURM_ACCOUNT,null}        # null: the cluster's default account
qos: ${oc.env:ULRZOO_SLURM_QOS,null}
timeout_min: ${oc.env:ULRZOO_SLURM_TIMEOUT_MIN,1440}  # per job; a killed job resumes from last.ckpt when rerun
cpus_per_task: ${oc.env:ULRZOO_SLURM_CPUS,8}
mem_gb: ${oc.env:ULRZOO_SLURM_MEM_GB,64}
array_parallelism: ${oc.env:ULRZOO_SLURM_MAX_PARALLEL,32}  # jobs of the sweep running at once
name: ulrzoo-${oc.select:sweep.name,multirun}   # the SLURM job name
nodes: 1
tasks_per_node: 1
gpus_per_node: 1
setup: null           # shell lines run before the job, e.g. ["module load cuda", "source .venv/bin/activate"]
