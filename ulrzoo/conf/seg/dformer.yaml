# DFormer RGB-D encoder (own implementation, official parameter names) + Ham head (NMF, runs on CPU and GPU).
# The paper does not name its DFormer variant: the paper scale uses Large, the most common SUN RGB-D
# setting (and the paper's 0.22 s per image suggests a large model); the quick scale a Tiny with fewer blocks.
name: dformer
rgb_only: false                        # takes a depth stream: with data.depth=true the ULR depth frame
_target_: ulrzoo.models.dformer.DFormerSeg
num_classes: ${num_classes}
variant: ${scale.dformer.variant}
depths: ${scale.dformer.depths}
head: ham                              # ham | mlp
depth_source: ${ulrzoo_if:${data.depth},depth,rgb}   # rgb (official RGB-only: RGB stands in for depth) | zeros | depth
checkpoint: ${ulrzoo_weight:${scale.dformer.pretrained}}   # DFormer_<Variant>.pth.tar; null key = random by design
allow_random: ${weights.allow_random}
drop_path_rate: 0.1
# eps of the decode head's BatchNorms. Official DFormer: local_configs/{NYUDepthv2,SUNRGBD}/DFormer_*.py set
# C.bn_eps = 1e-3; models/builder.py EncoderDecoder.init_weights passes it to utils/init_func.py init_weight,
# which sets m.eps on every norm layer of the decode head (the encoder's BatchNorms keep PyTorch's 1e-5).
bn_eps: 1.0e-3
# norm0..norm3 (per-stage LayerNorms the official forward never applies): the current official code no longer
# creates them (models/encoders/DFormer.py, commented out). false = that structure; checkpoints with the
# entries still load (checked, then dropped). true = keep them, for an exact key round trip with old checkpoints.
stage_norms: false
