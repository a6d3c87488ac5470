# The built-in set (ulrzoo.privacy.synthetic): 130 test images in the paper's proportions.
num: null       # N images, the proportions kept (default 130)
split: test     # test | train (the attacker's: other scenes and items)
