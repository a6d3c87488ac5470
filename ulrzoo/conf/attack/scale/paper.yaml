# @package _global_
arch: rrdb      # the paper's RRDB generator on the 96x96 bicubic copy
hr: 384
sr_in: 96
steps: 20000
num: 2000
crop: 128
percep: 0.05    # with the pretrained VGG19 (scale=paper refuses to start without it)
