# @package _global_
# Table 3's SAM rows with both heads: ulrzoo's conv head (the default) and SAM's own mask decoder
# (seg.head=sam_decoder, as Medical SAM Adapter trains it), same seeds, for the report's `ours` table.
#   python -m ulrzoo -m +sweep=sam_heads                           (quick scale, CPU)
#   python -m ulrzoo -m +sweep=sam_heads scale=paper trainer=gpu   (with the official SAM checkpoint)
defaults:
  - /zoo_sweep
  - _self_

sweep:
  name: sam_heads

hydra:
  sweeper:
    entries: [pp384-sam, pp384-sam-dec, pp-sam, pp-sam-dec, srpp-sam, srpp-sam-dec,
              mmtsr-sam, mmtsr-sam-dec, mmtseg-sam, mmtseg-sam-dec, fjl-sam, fjl-sam-dec]
