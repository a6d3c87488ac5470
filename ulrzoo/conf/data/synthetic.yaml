# The embedded dataset: procedurally rendered indoor scenes with the paper's 14 classes.
# Split sizes default to a tenth of the paper's SUN RGB-D split (9000/668/667).
name: synthetic
_target_: ulrzoo.data.datamodule.ULRDataModule
dataset:
  _target_: ulrzoo.data.synthetic.SyntheticScenes
  _partial_: true
  hr_size: ${scale.hr}
  seed: 0          # which scenes: fixed, independent of the training seed
splits: {train: 900, val: 67, test: 67}
degradation: ${degrade}
batch_size: ${scale.batch_size}
eval_batch_size: null
num_workers: 0
num_classes: ${num_classes}
seed: ${seed}      # training shuffle order
depth: false       # true: samples carry depth_hr / depth_lr (16-bit, the same degradation as RGB)
