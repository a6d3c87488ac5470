# Any timm model as the frozen feature extractor (weights from a local file).
_target_: ulrzoo.models.afe.TimmFeatures
model_name: resnet10t
weights: ${ulrzoo_weight:timm_${.model_name}}   # HF cache models--timm--<name>.<tag> or weights_dir/<name>.<tag>.safetensors
allow_random: ${weights.allow_random}
