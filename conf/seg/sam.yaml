# SAM ViT image encoder built for the run's image size, with Medical-SAM-Adapter adapters and a semantic head.
# Only the adapters and the head train.
name: sam
rgb_only: true
_target_: ulrzoo.models.sam_adapter.SamAdapterSeg
num_classes: ${num_classes}
img_size: ${scale.hr}
variant: ${scale.vit.variant}
embed_dim: ${scale.vit.embed_dim}
depth: ${scale.vit.depth}
num_heads: ${scale.vit.num_heads}
global_attn_indexes: ${scale.vit.global_attn_indexes}
window_size: ${scale.vit.window_size}
checkpoint: ${ulrzoo_weight:${scale.vit.pretrained}}   # sam_vit_b_01ec64.pth ...; null key = random by design
allow_random: ${weights.allow_random}
