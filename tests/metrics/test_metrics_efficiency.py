"""Parameter counts, FLOPs against analytic 2*MACs, and the latency timer's protocol."""

from __future__ import annotations

import time

import pytest
import torch
from torch import nn

from ulrzoo.metrics.efficiency import count_parameters, flops_per_image, time_inference


def test_count_parameters_with_frozen_and_tied_parts():
    first, second = nn.Linear(4, 3), nn.Linear(3, 2)
    for p in first.parameters():
        p.requires_grad_(False)
    model = nn.Sequential(first, nn.ReLU(), second)
    assert count_parameters(model) == {"total": 4 * 3 + 3 + 3 * 2 + 2, "trainable": 3 * 2 + 2}
    tied = nn.Sequential(second, second)  # the same layer twice is counted once
    assert count_parameters(tied) == {"total": 8, "trainable": 8}
    with pytest.raises(TypeError, match="nn.Module"):
        count_parameters(lambda x: x)


def test_flops_linear_is_two_macs_per_image():
    layer = nn.Linear(5, 7)
    assert flops_per_image(layer, torch.rand(1, 5)) == 2 * 5 * 7
    assert flops_per_image(layer, torch.rand(4, 5)) == 2 * 5 * 7


def test_flops_conv2d_is_two_macs():
    conv = nn.Conv2d(3, 8, kernel_size=3, padding=1)
    h, w = 10, 12
    macs = h * w * 8 * 3 * 3 * 3
    assert flops_per_image(conv, torch.rand(1, 3, h, w)) == 2 * macs
    strided = nn.Conv2d(3, 4, kernel_size=3, stride=2)  # output 4 x 5
    assert flops_per_image(strided, (torch.rand(2, 3, h, w),)) == 2 * 4 * 5 * 4 * 3 * 9


def test_time_inference_protocol():
    calls, grad_flags = [], []

    def slow(x: torch.Tensor) -> torch.Tensor:
        calls.append(1)
        grad_flags.append(torch.is_grad_enabled())
        time.sleep(0.01)
        return x * 2

    out = time_inference(slow, torch.rand(1, 3), warmup=2, repeats=5, device="cpu")
    assert len(calls) == 2 + 5
    assert not any(grad_flags)
    assert out["repeats"] == 5
    assert 0.009 <= out["median_s"] < 1.0 and 0.009 <= out["mean_s"] < 1.0
    with pytest.raises(ValueError, match="batch 1"):
        time_inference(slow, torch.rand(2, 3))
    with pytest.raises(ValueError, match="repeats"):
        time_inference(slow, torch.rand(1, 3), repeats=0)
