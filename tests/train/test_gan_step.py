"""One GAN training step (FJL: generator, then discriminator) computes the discriminator's gradients once, in
the discriminator step: the generator's graph must not reach the discriminator's weights (they would get
gradients for nothing, about 8% of a quick FJL-SAM step)."""

from __future__ import annotations

import lightning as L
import torch
from torch.utils.data import DataLoader

from ulrzoo.train.run import build_module


class _Batches(torch.utils.data.Dataset):
    def __init__(self, n: int) -> None:
        g = torch.Generator().manual_seed(0)
        self.items = [{"hr": torch.rand(3, 32, 32, generator=g), "lr": torch.rand(3, 8, 8, generator=g),
                       "label": torch.randint(0, 14, (32, 32), generator=g)} for _ in range(n)]

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict:
        return self.items[i]


def test_the_generator_step_leaves_the_discriminator_out_of_its_graph(tiny_cfg, tmp_path):
    # No bicubic skip: its zero-initialised last conv would pass no gradient to the first conv at step one.
    cfg, _ = tiny_cfg("fjl", "deeplab", tmp_path, "pipeline.sr_from=init", "pipeline.seg_from=init",
                      "scale.sr_bicubic_skip=false")
    module = build_module(cfg, stages={})
    computed = {name: 0 for name, p in module.disc.named_parameters()}
    for name, p in module.disc.named_parameters():
        p.register_hook(lambda grad, name=name: computed.__setitem__(name, computed[name] + 1))
    sr_grads = []
    first_sr = next(p for p in module.sr.parameters() if p.requires_grad)
    first_sr.register_hook(lambda grad: sr_grads.append(grad.abs().sum().item()))
    trainer = L.Trainer(max_steps=2 * 3, accelerator="cpu", logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, limit_val_batches=0)
    trainer.fit(module, train_dataloaders=DataLoader(_Batches(6), batch_size=2))
    assert computed and set(computed.values()) == {3}     # 3 batches: once each, in the discriminator step
    assert len(sr_grads) == 3 and all(g > 0 for g in sr_grads)   # the generator still learns from every term
    assert all(p.requires_grad for p in module.disc.parameters())  # and the discriminator is trainable again
