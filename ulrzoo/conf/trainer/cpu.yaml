# The Lightning Trainer, built by `hydra.utils.instantiate` (ulrzoo.run adds the loggers, callbacks and
# the run folder).
_target_: lightning.pytorch.Trainer
accelerator: cpu
devices: 1
precision: 32-true
max_epochs: ${pipeline.max_epochs}
limit_train_batches: ${scale.limit_train_batches}
limit_val_batches: ${scale.limit_val_batches}
log_every_n_steps: 5
num_sanity_val_steps: 0
enable_model_summary: false
enable_progress_bar: true
deterministic: false
gradient_clip_val: null
