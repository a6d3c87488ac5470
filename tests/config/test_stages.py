"""Stage memoization: the key follows the config parts that matter, reuse skips training, a lock trains once."""

from __future__ import annotations

import multiprocessing as mp
import time
from pathlib import Path

from ulrzoo.config.stages import ensure_stage, stage_key, stage_overrides
from ulrzoo.config.validation import compose


def _key(stage: str, *overrides: str) -> str:
    return stage_key(compose(stage_overrides(list(overrides), stage)))


def test_key_depends_on_what_the_stage_uses_only():
    base = _key("hr_seg", "+pipeline=fjl", "+seg=deeplab")
    assert base == _key("hr_seg", "+pipeline=ours", "+seg=deeplab")          # the run's own pipeline: irrelevant
    assert base == _key("hr_seg", "+pipeline=fjl", "+seg=deeplab", "pipeline.alpha=0.5")
    assert base == _key("hr_seg", "+pipeline=fjl", "+seg=deeplab", "degrade.lr_size=8")  # HR stage ignores LR
    assert base != _key("hr_seg", "+pipeline=fjl", "+seg=sam")
    assert base != _key("hr_seg", "+pipeline=fjl", "+seg=deeplab", "seed=1")
    assert base != _key("hr_seg", "+pipeline=fjl", "+seg=deeplab", "scale=paper")
    sr = _key("sr_pretrain", "+pipeline=fjl", "+seg=deeplab")
    assert sr == _key("sr_pretrain", "+pipeline=fjl", "+seg=sam")              # SR pretraining has no segmenter
    assert sr != _key("sr_pretrain", "+pipeline=fjl", "+seg=deeplab", "degrade.lr_size=8")
    assert sr != _key("sr_pretrain", "+pipeline=fjl", "+seg=deeplab", "degrade=area")
    assert sr == _key("sr_pretrain", "+pipeline=ours", "+seg=dformer", "data.depth=true")  # SR never sees depth
    assert _key("hr_seg", "+seg=dformer") != _key("hr_seg", "+seg=dformer", "data.depth=true")
    assert stage_overrides(["+pipeline=fjl", "disc=sad", "seed=3", "data.splits.train=5"], "hr_seg") == [
        "seed=3", "data.splits.train=5", "+pipeline=hr_seg", "trainer.devices=1"]


def _fake_train(log: Path):
    def train(cfg, stage_dir: Path, overrides=()) -> dict:
        with open(log, "a") as f:
            f.write(f"{cfg.pipeline.name}\n")
        time.sleep(1.0)  # long enough for the other process to hit the lock
        stage_dir.mkdir(parents=True, exist_ok=True)
        (stage_dir / "weights.pt").write_bytes(b"")
        return {}
    return train


def _worker(cache: str, log: str, queue) -> None:
    rec = ensure_stage("hr_seg", ["+seg=deeplab", "seed=5"], cache, train=_fake_train(Path(log)))
    queue.put(rec.status)


def test_reuse_and_retrain(tmp_path):
    log = tmp_path / "trainings.log"
    args = dict(stage="hr_seg", run_overrides=["+seg=deeplab"], cache_dir=tmp_path / "c", train=_fake_train(log))
    first = ensure_stage(**args)
    second = ensure_stage(**args)
    assert (first.status, second.status) == ("trained", "reused") and first.key == second.key
    assert log.read_text().splitlines() == ["hr_seg"]
    third = ensure_stage(**args, retrain=True)
    assert third.status == "trained" and log.read_text().splitlines() == ["hr_seg", "hr_seg"]
    assert len(list((tmp_path / "c").glob("hr_seg-*.replaced-*"))) == 1   # the old result is kept aside


def test_two_processes_train_a_stage_once(tmp_path):
    log, cache = tmp_path / "trainings.log", tmp_path / "cache"
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(str(cache), str(log), queue)) for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=120)
        assert p.exitcode == 0
    assert sorted(queue.get(timeout=5) for _ in procs) == ["reused", "trained"]
    assert log.read_text().splitlines() == ["hr_seg"]


def test_tiny_overrides_reach_the_stage(tmp_path, tiny):
    cfg = compose(stage_overrides(["+pipeline=fjl", "+seg=deeplab"] + tiny(tmp_path), "sr_pretrain"))
    assert cfg.scale.hr == 32 and cfg.data.splits.train == 8 and cfg.pipeline.name == "sr_pretrain"
    assert cfg.disc.num_classes == 0 and cfg.afe._target_.endswith("VGGFeatures")
