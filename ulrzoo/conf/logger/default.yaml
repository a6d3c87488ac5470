# Dashboards. The switches below choose them; `build` holds each logger's class and arguments, built by
# `hydra.utils.instantiate` (ulrzoo.loggers adds the run folder and, for wandb, its name, group, id, mode).
csv: true            # always written: <run>/logs/csv/version_N/metrics.csv
tensorboard: false   # true: <run>/logs/tensorboard
wandb:
  enabled: true
  mode: null         # null: WANDB_MODE if set, else online when an API key is configured, else offline
  project: ulrzoo
  entity: null
  group: null        # null: <zoo entry, else pipeline-seg>-<scale>; a sweep sets its name (sweeps/zoo_sweep.yaml)
  name: null         # null: <zoo entry, else pipeline-seg>-<scale>-seed<seed>; in a sweep, the job's folder name
  log_images: true   # the qualitative grid at each validation
build:
  csv: {_target_: lightning.pytorch.loggers.CSVLogger, name: csv}   # version=None: a resume adds version_N+1
  tensorboard: {_target_: lightning.pytorch.loggers.TensorBoardLogger, name: tensorboard}
  wandb: {_target_: lightning.pytorch.loggers.WandbLogger, project: "${logger.wandb.project}",
          entity: "${logger.wandb.entity}", resume: allow, log_model: false}
