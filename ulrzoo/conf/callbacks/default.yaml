# Trainer callbacks, each built by `hydra.utils.instantiate` (ulrzoo.run.make_trainer adds the run's folder
# and label, which only exist at run time). A null entry is not built: e.g. callbacks.progress_bar=null.
checkpoint:      # best.ckpt: ranked at the end of each validation (a kill between saves cannot lose a ranking)
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  filename: best
  monitor: ${pipeline.monitor}
  mode: max
  save_top_k: 1
  save_last: false
  save_on_train_epoch_end: false
  enable_version_counter: false
last_checkpoint: # last.ckpt after every epoch, and every N steps (checkpoint.every_n_train_steps): exact resume
  _target_: ulrzoo.resume.LastCheckpoint
  every_n_train_steps: ${checkpoint.every_n_train_steps}
rng_state:       # torch / numpy / python RNG states in every checkpoint, restored on resume
  _target_: ulrzoo.resume.RNGState
progress_bar:   # built only while trainer.enable_progress_bar is true
  _target_: ulrzoo.callbacks.LabelledProgressBar
samples:        # the qualitative grid (dashboards) and the test samples (qualitative.png, samples.npz)
  _target_: ulrzoo.callbacks.SampleGrid
  rows: ${grid_rows}
  ignore_index: ${ignore_index}
  log_images: ${logger.wandb.log_images}   # sent to the dashboards that take images (wandb, TensorBoard)
