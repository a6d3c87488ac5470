"""The one inference path: ``ULRModel`` and its ``Preprocess`` (``model``), loading any model file
(``checkpoint.load_checkpoint``), the part builders (``parts``), the model-file formats (``model_file``), the
authors' released file (``ulr2ss``) and prediction on images and videos (``predict``).

    from ulrzoo.inference import load_checkpoint
    loaded = load_checkpoint("outputs/runs/ours-deeplab/quick-seed0")
    sr, logits = loaded.model(loaded.preprocess(frame))
"""

from ulrzoo.inference.checkpoint import LoadedModel, load_checkpoint
from ulrzoo.inference.model import (
    DEPTH_RANGE_MM,
    Inference,
    Preprocess,
    ULRModel,
    depth_from_mm,
    prepare_pil,
    prepare_run,
    resolve_device,
    to_rgb_pil,
    upsample_input,
)

__all__ = ["DEPTH_RANGE_MM", "Inference", "LoadedModel", "Preprocess", "ULRModel", "depth_from_mm", "load_checkpoint",
           "prepare_pil", "prepare_run", "resolve_device", "to_rgb_pil", "upsample_input"]
