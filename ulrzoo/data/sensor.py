"""What a native ultra-low-resolution sensor delivers (``degrade=sensor``), beyond the paper's bicubic simulation.

    HR sRGB image in [0, 1]
      -> (optional) linear light: x ** gamma          the HR file is gamma-encoded, photons are not
      -> pixel binning: each LR pixel is the exact area mean of its HR footprint (the sensor integrates light)
      -> shot and read noise, Poisson-Gaussian in electrons: e = Poisson(full_well * x) + N(0, read_noise^2)
      -> x = e / full_well, clipped to [0, 1]
      -> (optional) back to sRGB: x ** (1 / gamma)
      -> 8-bit quantisation

So, without gamma, a pixel of true value x has mean x and variance x / full_well + (read_noise / full_well)^2
(before the 8-bit rounding), the textbook Poisson-Gaussian model. The noise of an image is a function of
(seed, its bytes), so a data set degrades the same way in every epoch, run and process, whatever the order.
"""

from __future__ import annotations

import hashlib

import torch
from torch import Tensor

from ulrzoo.data.degrade import Degradation, _check_image, quantize8, resize


class SensorDegradation(Degradation):
    """Binning, Poisson-Gaussian noise, 8-bit quantisation (and optional gamma) to ``lr_size``.

    Args:
        lr_size: side of the square ULR frame (16).
        full_well: electrons at full scale (white); shot noise falls as it grows.
        read_noise: read-out noise, electrons rms.
        gamma: None for no transfer curve, else the exponent of the HR image's encoding (2.2 for sRGB-like).
        seed: the noise seed; each image's noise also depends on its content.
    """

    def __init__(self, lr_size: int = 16, full_well: float = 1000.0, read_noise: float = 5.0,
                 gamma: float | None = None, seed: int = 0) -> None:
        super().__init__(lr_size=lr_size, method="area", quantize=True)
        if not full_well > 0:
            raise ValueError(f"SensorDegradation: full_well must be > 0 electrons, got {full_well!r}")
        if not read_noise >= 0:
            raise ValueError(f"SensorDegradation: read_noise must be >= 0 electrons, got {read_noise!r}")
        if gamma is not None and not gamma > 0:
            raise ValueError(f"SensorDegradation: gamma must be > 0 or null, got {gamma!r}")
        self.full_well, self.read_noise = float(full_well), float(read_noise)
        self.gamma, self.seed = (None if gamma is None else float(gamma)), int(seed)

    def _generator(self, image: Tensor) -> torch.Generator:
        digest = hashlib.sha256(image.detach().cpu().contiguous().numpy().tobytes()).digest()
        return torch.Generator().manual_seed((int.from_bytes(digest[:8], "little") + self.seed) % 2**63)

    def _one(self, hr: Tensor) -> Tensor:
        linear = hr.clamp(0, 1) if self.gamma is None else hr.clamp(0, 1) ** self.gamma
        binned = resize(linear, self.lr_size, "area").double()
        g = self._generator(hr)
        electrons = torch.poisson(binned * self.full_well, generator=g)
        electrons = electrons + self.read_noise * torch.randn(binned.shape, generator=g, dtype=torch.float64)
        signal = (electrons / self.full_well).clamp(0, 1)
        if self.gamma is not None:
            signal = signal ** (1.0 / self.gamma)
        return quantize8(signal.to(hr.dtype))

    def __call__(self, hr: Tensor) -> Tensor:
        _check_image(hr, "SensorDegradation")
        if hr.shape[-3] != 3:
            raise ValueError(f"SensorDegradation: expected 3 RGB channels at dim -3, got shape {tuple(hr.shape)}")
        return self._one(hr) if hr.dim() == 3 else torch.stack([self._one(image) for image in hr])

    def __repr__(self) -> str:
        return (f"SensorDegradation(lr_size={self.lr_size}, full_well={self.full_well:g}, "
                f"read_noise={self.read_noise:g}, gamma={self.gamma}, seed={self.seed})")
