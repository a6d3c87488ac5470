"""The quick attacker's generator (ShuffleSR): any 2^a 3^b scale, 384 from 8/16/32, bicubic at init."""

import pytest
import torch
import torch.nn.functional as F

from ulrzoo.models.sr import ShuffleSR, prime_steps


@pytest.mark.parametrize("scale, steps", [(24, [3, 2, 2, 2]), (48, [3, 2, 2, 2, 2]), (12, [3, 2, 2]), (8, [2, 2, 2]),
                                          (1, [])])
def test_prime_steps_put_the_threes_first(scale, steps):
    assert prime_steps(scale) == steps


@pytest.mark.parametrize("scale", [5, 20, 0, 2.0])
def test_other_scales_are_refused(scale):
    with pytest.raises(ValueError, match="ShuffleSR: scale must be"):
        prime_steps(scale)


@pytest.mark.parametrize("lr", [8, 16, 32])
def test_it_outputs_384_and_starts_as_bicubic(lr):
    torch.manual_seed(0)
    net = ShuffleSR(scale=384 // lr, num_feat=16, num_block=1).eval()
    x = torch.rand(2, 3, lr, lr)
    with torch.no_grad():
        y = net(x)
    assert y.shape == (2, 3, 384, 384)
    assert torch.allclose(y, F.interpolate(x, scale_factor=384 // lr, mode="bicubic", align_corners=False), atol=1e-6)


def test_it_learns_and_rejects_a_wrong_batch():
    torch.manual_seed(0)
    net = ShuffleSR(scale=6, num_feat=8, num_block=1)
    x, target = torch.rand(2, 3, 4, 4), torch.rand(2, 3, 24, 24)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    first = None
    for _ in range(30):
        loss = (net(x) - target).abs().mean()
        first = first if first is not None else float(loss)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss) < first * 0.9
    with pytest.raises(ValueError, match=r"expected a \(B, 3, h, w\) image batch"):
        net(torch.rand(3, 4, 4))


def test_a_run_config_with_sr_shuffle_checks_its_factor():
    from ulrzoo.config.compose import compose
    from ulrzoo.config.validation import validate
    from ulrzoo.core.errors import ConfigError

    base = ["+pipeline=ours", "+seg=deeplab", "sr=shuffle", "weights.allow_random=true"]
    validate(compose([*base, "scale.hr=96"]))   # 96 / 16 = 6 = 3 x 2: a generator can be built
    with pytest.raises(ConfigError, match="= 5 must be a product of 2s and 3s for sr=shuffle"):
        validate(compose([*base, "scale.hr=80"]))
