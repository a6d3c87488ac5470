# SUN RGB-D from a prepared cache (ulrzoo prepare sunrgbd src=SRC out=PATH).
#   python -m ulrzoo +pipeline=fjl +seg=deeplab data=sunrgbd data.root=PATH
# Items are resized on load to scale.hr when it differs from the cache's crop (384 by default).
name: sunrgbd
_target_: ulrzoo.data.prepared.prepared_datamodule
root: ???                 # the prepared cache folder
hr_size: ${scale.hr}
splits: {train: null, val: null, test: null}   # null = every item of the split; an int takes the first N
degradation: ${degrade}
batch_size: ${scale.batch_size}
eval_batch_size: null
num_workers: 2
num_classes: ${num_classes}
seed: ${seed}             # training shuffle order
depth: false              # true: samples carry depth_hr / depth_lr (needs a cache prepared with depth)
