"""The native-sensor degradation (degrade=sensor): binning, Poisson-Gaussian noise, 8-bit output, gamma."""

from __future__ import annotations

import pytest
import torch
from hydra.utils import instantiate

from ulrzoo.config.validation import ConfigError, compose, validate
from ulrzoo.data.sensor import SensorDegradation


@pytest.mark.parametrize("level", [0.1, 0.3, 0.6, 0.85])   # >= 5 sigma from the clip at 1
def test_noise_mean_and_variance_follow_the_poisson_gaussian_model(level):
    full_well, read = 1000.0, 6.0
    sensor = SensorDegradation(lr_size=256, full_well=full_well, read_noise=read, gamma=None)
    out = sensor(torch.full((3, 256, 256), level, dtype=torch.float64))   # 196,608 pixels of one true value
    # textbook: var = x / full_well + (read / full_well)^2, plus the 8-bit rounding's 1 / (12 * 255^2)
    expected_var = level / full_well + (read / full_well) ** 2 + 1 / (12 * 255**2)
    assert abs(out.mean().item() - level) < 4 * (expected_var / out.numel()) ** 0.5 + 1e-4
    assert out.var().item() == pytest.approx(expected_var, rel=0.03)
    assert torch.equal(out, torch.round(out * 255) / 255)                  # on the 8-bit grid


def test_without_noise_it_is_exact_binning_and_the_gamma_round_trip():
    quiet = dict(full_well=1e12, read_noise=0.0)
    hr = torch.rand(3, 32, 32, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    binned = hr.reshape(3, 16, 2, 16, 2).mean(dim=(2, 4))                # each LR pixel: its 2x2 block
    assert torch.allclose(SensorDegradation(16, gamma=None, **quiet)(hr), torch.round(binned * 255) / 255, atol=1e-9)
    linear_binned = (hr ** 2.2).reshape(3, 16, 2, 16, 2).mean(dim=(2, 4)) ** (1 / 2.2)   # binning in linear light
    assert torch.allclose(SensorDegradation(16, gamma=2.2, **quiet)(hr), torch.round(linear_binned * 255) / 255,
                          atol=1e-9)


def test_noise_is_a_function_of_seed_and_image_only():
    images = torch.rand(3, 3, 64, 64, generator=torch.Generator().manual_seed(1))
    sensor = SensorDegradation(16, full_well=100.0)
    batch = sensor(images)
    assert batch.shape == (3, 3, 16, 16)
    assert torch.equal(batch[2], sensor(images[2]))                        # order and batching do not matter
    assert torch.equal(sensor(images[0]), sensor(images[0]))
    assert not torch.equal(sensor(images[0]), SensorDegradation(16, full_well=100.0, seed=1)(images[0]))


def test_degrade_sensor_is_an_ordinary_override(tmp_path):
    cfg = compose(["+pipeline=fjl", "+seg=deeplab", "degrade=sensor", f"paths.output_dir={tmp_path}"])
    validate(cfg)
    sensor = instantiate(cfg.degrade)
    assert isinstance(sensor, SensorDegradation) and sensor.gamma == 2.2 and sensor.lr_size == 16
    with pytest.raises(ConfigError, match="degrade.full_well=0.0: must be"):
        validate(compose(["+pipeline=fjl", "+seg=deeplab", "degrade=sensor", "degrade.full_well=0.0",
                          f"paths.output_dir={tmp_path}"]))
