# AM-RADIO through torch.hub with source="local": a local clone of NVlabs/RADIO plus a checkpoint file.
_target_: ulrzoo.models.afe.RadioFeatures
repo_dir: ${ulrzoo_weight:radio_repo}          # weights_dir/RADIO or torch hub's NVlabs_RADIO_main clone
checkpoint: ${ulrzoo_weight:${.version}}      # radio_v2.5-g.pth.tar (weights_dir, torch hub or HF cache)
version: radio_v2.5-g
allow_random: ${weights.allow_random}
