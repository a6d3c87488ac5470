# The user's own images and label PNGs (e.g. the paper's 90-image zero-shot set); see ulrzoo/data/folder.py.
#   python -m ulrzoo ... data=folder data.images=DIR data.labels=DIR data.label_map=nyu40
# Labels pair by stem: <stem>.png or <stem>_label.png (also _labels, _seg, _gt).
name: folder
_target_: ulrzoo.data.folder.folder_datamodule
images: ???
labels: ???
label_map: paper14   # paper14 | nyu13 | nyu40 | sun37 | an explicit list (entry i = class of value i, 255 = ignore)
hr_size: ${scale.hr}
degradation: ${degrade}
batch_size: ${scale.batch_size}
eval_batch_size: null
num_workers: 0
num_classes: ${num_classes}
seed: ${seed}        # training shuffle order
depth: false         # folders carry no depth; true is refused
fractions: null      # null: every file is test; or {train: 0.8, val: 0.1, test: 0.1} (seeded split)
split_seed: 0        # seed of that split, apart from the training seed so seed sweeps share one test set
resize: false        # true: resize (bicubic / nearest) to hr_size instead of centre-cropping
