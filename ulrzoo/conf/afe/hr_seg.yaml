# Not in the paper: the encoder of the hr_seg stage (the segmenter trained on HR images, which `ours` loads
# anyway) as the frozen extractor of L_fea. Offline and task-aware: at the quick scale, where no foundation
# model can be loaded, it carries real semantics where a random timm network carries none.
# The run builds it from the run's seg config and loads the stage's `seg` weights into it
# (ulrzoo.run.build_module); it stays frozen, in eval mode, and out of weights.pt.
_target_: ulrzoo.models.afe.SegmenterFeatures
from_stage: hr_seg
