# The navigation worlds as training data: frames from random robot poses in random simulated houses
# (ulrzoo.nav.simworld; MuJoCo, headless), rendered once into a prepared cache under paths.cache_dir.
#   python -m ulrzoo +pipeline=ours +seg=deeplab data=simworld
name: simworld
_target_: ulrzoo.nav.simworld.simworld_datamodule
root: ${paths.cache_dir}/simworld
world_seed: 0        # which houses and poses: fixed, independent of the training seed
hr_size: ${scale.hr}
splits: {train: 900, val: 67, test: 67}
degradation: ${degrade}
batch_size: ${scale.batch_size}
eval_batch_size: null
num_workers: 0
num_classes: ${num_classes}
seed: ${seed}        # training shuffle order
depth: false         # true: samples carry depth_hr / depth_lr (the cache always has depth)
