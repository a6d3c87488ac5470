# @package _global_
# The quick scale: an HR size larger than a quick run's 64 (text must survive at the output size).
hr: 128         # the attacker's HR (output) side
sr_in: 32       # the SR network's input side
steps: 400
num: 400        # train images
