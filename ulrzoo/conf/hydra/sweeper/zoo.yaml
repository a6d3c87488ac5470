# The zoo sweeper (ulrzoo/sweeper.py): one job per entry x the command line's own sweeps.
# A sweep file (sweeps/sweep/*.yaml) picks it and lists the entries; override with hydra.sweeper.entries=[a,b].
_target_: hydra_plugins.ulrzoo_plugins.ZooSweeper
entries: []            # zoo entry names (baselines/zoo.yaml; `ulrzoo zoo list`)
max_batch_size: null   # null: validate and launch all jobs at once; N: in batches of N
params: null           # extra sweep parameters, as for Hydra's basic sweeper
