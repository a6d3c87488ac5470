# ulrzoo: one run = one pipeline (a training recipe) x one segmentation backbone.
#   python -m ulrzoo +pipeline=fjl +seg=sam            (quick scale, embedded synthetic data)
#   python -m ulrzoo +pipeline=ours +seg=deeplab scale=paper trainer=gpu
# `pipeline` and `seg` are not in the defaults list: `+pipeline=...` / `+seg=...` append them.
defaults:
  - scale: quick
  - data: synthetic
  - degrade: bicubic
  - sr: rrdb
  - disc: null        # a pipeline picks rgb | sad; override with disc=...
  - afe: null         # a pipeline picks vgg | agglomerative | timm | radio; override with afe=...
  - trainer: cpu
  - callbacks: default
  - logger: default
  - paths: default
  - _self_

pipeline: ???   # pp | sr_pp | mmt_sr | mmt_seg | fjl | ours   (hr_seg and sr_pretrain are stages)
seg: ???        # deeplab | sam | dformer

seed: 0
zoo: null       # the baseline-zoo entry this run is (set by `ulrzoo zoo run` and the sweeps)
num_classes: 14
ignore_index: 255
count_background: true   # the authors' evaluator counts class 0 (background) as a class

optim:                    # the optimiser of every trained part and of the discriminator (a partial: params later)
  _target_: torch.optim.Adam
  _partial_: true
  lr: ${scale.lr}         # paper 1e-4; the quick scale's recipe says why it differs
  betas: [0.9, 0.999]
  weight_decay: 0.0

weights:                  # pretrained files (ulrzoo weights lists what a run needs)
  dir: ${paths.weights_dir}
  search_caches: true     # also look in the torch hub / Hugging Face caches (offline); false: weights.dir only
  allow_random: ${scale.allow_random_weights}   # missing file: random init + one warning (true) or an error (false)

metrics:                  # local backbone weights of the test image metrics (null when not found: metric skipped)
  lpips_weights: ${ulrzoo_weight:alexnet}
  fid_weights: ${ulrzoo_weight:fid_inception}

checkpoint:
  every_n_train_steps: null   # also save last.ckpt every N steps (resume mid-epoch); null = end of each epoch

stage:
  retrain: false   # true: train the prerequisite stages again even when cached
retrain: false     # true: run again even when this run's results.json exists
grid_rows: 4       # samples in the qualitative grid

run_name: ${oc.select:pipeline.name,unset}-${oc.select:seg.name,unset}

hydra:
  run:   # the suffix keeps the overrides that change the run (ulrzoo/identity.py, the one table of them)
    dir: ${paths.output_dir}/runs/${run_name}/${scale.name}-seed${seed}${ulrzoo_tag:${hydra:overrides.task}}
  sweep:
    dir: ${paths.output_dir}/sweeps/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${run_name}-${scale.name}-seed${seed}${ulrzoo_tag:${hydra:overrides.task}}
  job:
    chdir: false
