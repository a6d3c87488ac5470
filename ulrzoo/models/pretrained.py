"""Local-only pretrained weights for model modules: find the file, or fail clearly, or warn once.

Nothing here downloads. A network that wants pretrained weights takes a local path; when
the path is missing it either raises ``FileNotFoundError`` (naming the file and where to get
it) or, when the caller allows random initialisation, warns once per (owner, path) and lets
the caller keep its random weights.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from ulrzoo.core.errors import reset_warn_once, unseen_keys, warn_once  # noqa: F401  (re-exported)

__all__ = ["warn_once", "unseen_keys", "resolve_weights_file", "load_state_dict_file", "reset_warn_once"]

def resolve_weights_file(
    path: str | os.PathLike | None,
    *,
    owner: str,
    what: str,
    how_to_get: str,
    allow_random: bool,
) -> Path | None:
    """Return ``path`` as an existing file, or ``None`` when the caller should keep random weights.

    Args:
        path: local file path, or None (random init on purpose: returns None, no warning).
        owner: who asks (class name), used in messages and as the warn-once key.
        what: what the file is, e.g. "SAM ViT-B checkpoint (sam_vit_b_01ec64.pth)".
        how_to_get: where to obtain it and where to put it.
        allow_random: when the file is missing, warn once and return None instead of raising.

    Raises:
        FileNotFoundError: the file is missing and ``allow_random`` is False.
        IsADirectoryError: the path names a folder, not a file.
    """
    if path is None:
        return None
    file = Path(os.path.expanduser(os.fspath(path)))
    if file.is_dir():
        raise IsADirectoryError(f"{owner}: the {what} path '{file}' is a folder; pass the weights file itself.")
    if file.is_file():
        return file
    message = f"{owner}: {what} not found at '{file}'. {how_to_get}"
    if not allow_random:
        raise FileNotFoundError(message + " (Or set allow_random=True to train from random initialisation.)")
    warn_once((owner, str(file)), message + " Using RANDOM initialisation instead (allow_random=True).")
    return None


def load_state_dict_file(path: str | os.PathLike, *, owner: str) -> dict[str, torch.Tensor]:
    """Load a state dict from a ``.pth``/``.pt``/``.bin``/``.ckpt`` (torch, weights_only) or ``.safetensors`` file.

    A dict wrapping the weights under ``state_dict``, ``model`` or ``state_dict_ema`` is unwrapped (first match),
    and a ``module.`` prefix (from DataParallel/DDP) is stripped.
    """
    file = Path(path)
    try:
        if file.suffix == ".safetensors":
            from safetensors.torch import load_file

            state = load_file(str(file), device="cpu")
        else:
            state = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as error:  # corrupt file, pickled code objects, wrong format
        raise RuntimeError(
            f"{owner}: could not read weights from '{file}' ({type(error).__name__}: {error}). "
            "Expected a plain torch state dict (torch.save(model.state_dict(), ...)) or a .safetensors file."
        ) from error
    for wrapper in ("state_dict", "model", "state_dict_ema"):
        if isinstance(state, dict) and isinstance(state.get(wrapper), dict):
            state = state[wrapper]
            break
    if not isinstance(state, dict) or not all(isinstance(k, str) for k in state):
        raise RuntimeError(f"{owner}: '{file}' does not hold a state dict (a mapping of names to tensors).")
    if state and all(k.startswith("module.") for k in state):
        state = {k[len("module."):]: v for k, v in state.items()}
    return state
