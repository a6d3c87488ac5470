csv: true            # always written: <run>/logs/csv/metrics.csv
tensorboard: false   # true: <run>/logs/tensorboard
wandb:
  enabled: true
  mode: null         # null: WANDB_MODE if set, else online when an API key is configured, else offline
  project: ulrzoo
  entity: null
  group: null        # null: <zoo entry, else pipeline-seg>-<scale>; a sweep sets its name (sweeps/zoo_sweep.yaml)
  name: null         # null: <zoo entry, else pipeline-seg>-<scale>-seed<seed>; in a sweep, the job's folder name
  log_images: true   # the qualitative grid at each validation
