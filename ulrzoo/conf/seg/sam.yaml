# SAM ViT image encoder built for the run's image size, with Medical-SAM-Adapter adapters and a semantic head.
# Only the adapters and the head train (docs/BACKBONES.md: parameter counts of both heads, time ratios).
name: sam
rgb_only: true
_target_: ulrzoo.models.sam_adapter.SamAdapterSeg
num_classes: ${num_classes}
# img_size: the encoder's internal size; inputs are resized to it and the logits back. The paper's SAM rows take
#   10.95x PP-Deep's time; vit_b at 384 costs 1.25x DeepLab's FLOPs (1.4x its CPU time), while vit_b at 1024
#   (SAM's native grid, `seg.img_size=1024`) costs 10.4x and vit_h at 384 (`scale.vit.variant=vit_h`) 9.1x:
#   either fits the paper's timing, today's default does not (docs/BACKBONES.md).
img_size: ${scale.hr}
variant: ${scale.vit.variant}
embed_dim: ${scale.vit.embed_dim}
depth: ${scale.vit.depth}
num_heads: ${scale.vit.num_heads}
global_attn_indexes: ${scale.vit.global_attn_indexes}
window_size: ${scale.vit.window_size}
patch_size: ${scale.vit.patch_size}     # paper 16 (SAM's); quick 8: see conf/scale/quick.yaml
# train_encoder: true also trains the original encoder's weights (false: the paper's adapter protocol). At the
#   quick scale's random init it made no difference (hr_seg test mIoU .131 vs .132), so it stays false.
train_encoder: false
checkpoint: ${ulrzoo_weight:${scale.vit.pretrained}}   # sam_vit_b_01ec64.pth ...; null key = random by design
allow_random: ${weights.allow_random}
# head: conv = ulrzoo's light conv head (0.17 M, random init; the default: the paper only says it equips SAM with
#   "a semantic segmentation head", and every SAM result so far used it); sam_decoder = SAM's pretrained two-way
#   mask decoder with one mask token per class and an empty prompt (Medical SAM Adapter's head; 5.3 M).
head: conv
# adapter_init: zero = the adapters' up layers start at 0, so training starts from pretrained SAM (a deviation);
#   official = nn.Linear's default init for both layers, as Medical SAM Adapter.
adapter_init: zero
