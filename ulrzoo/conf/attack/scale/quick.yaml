# @package _global_
# The quick scale: the pixel-shuffle generator, straight to the paper's 384 (text must survive at the output size).
arch: shuffle   # conf/sr/shuffle.yaml (runs on the LR frame: sr_in is lr_size)
hr: 384         # the attacker's HR (output) side
sr_in: 16       # unused by arch=shuffle (set to lr_size)
steps: 1500     # lr_size=32: 911 s on one thread beside another training (2026-12-21; the bar: 20 min)
num: 300        # train images
