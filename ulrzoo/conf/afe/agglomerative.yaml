# @package _global_
# The AFE of `ours`: the scale decides (RADIOv2.5-g at paper scale, a small timm model at quick scale).
afe: ${scale.agglomerative}
