"""Issue #14 item 2: under DDP every test image is scored exactly once, and a result made with other
number-changing settings (processes, precision) is neither reused nor overwritten silently.

The CLI runs are `pp x deeplab` (nothing of the run trains; its HR stage trains once, on one device, in the
shared cache), so the 1- and 2-process runs score the same model and must give the same confusion matrix.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hydra.utils import instantiate

from ulrzoo.config.validation import compose

ODD_TEST_SPLIT = 5  # 2 processes: 3 + 2 images; a padding sampler would score one of them twice


def _args(root: Path, tiny, out: str, *extra: str) -> list[str]:
    args = ["+pipeline=pp", "+seg=deeplab"] + [o for o in tiny(root) if not o.startswith("disc.")]
    args = [a for a in args if not a.startswith(("paths.output_dir=", "data.splits.test="))]
    return args + [f"paths.output_dir={root}/{out}", f"data.splits.test={ODD_TEST_SPLIT}",
                   "data.eval_batch_size=1", "grid_rows=3", *extra]   # batch 1: the same arithmetic on every rank


def _cli(args: list[str], log: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "WANDB_MODE": "disabled"}
    with open(log, "w") as f:
        proc = subprocess.run([sys.executable, "-m", "ulrzoo", *args], env=env, stdout=f, stderr=subprocess.STDOUT,
                              text=True, timeout=600)
    return SimpleNamespace(returncode=proc.returncode, out=log.read_text())


def _results_path(out: str) -> Path:
    return Path(out.strip().splitlines()[-1].removeprefix("results: "))


@pytest.fixture(scope="module")
def pair(tmp_path_factory, tiny):
    """The same pp run on 1 process (out1) and on 2 DDP processes (out2), sharing one stage cache."""
    root = tmp_path_factory.mktemp("ddp_counts")
    runs = {}
    for devices, out in ((1, "out1"), (2, "out2")):
        res = _cli(_args(root, tiny, out, f"trainer.devices={devices}"), root / f"log{devices}.txt")
        assert res.returncode == 0, res.out[-4000:]
        runs[devices] = _results_path(res.out)
    return SimpleNamespace(root=root, runs=runs)


def test_one_and_two_processes_give_the_same_confusion_matrix(pair, tiny):
    one, two = (json.loads(pair.runs[n].read_text()) for n in (1, 2))
    assert one["test"]["images"] == two["test"]["images"] == ODD_TEST_SPLIT       # was 6 under DDP (padding)
    assert two["test"]["confusion_matrix"] == one["test"]["confusion_matrix"]
    assert two["test"]["mIoU"] == one["test"]["mIoU"]
    assert two["execution"]["world_size"] == 2 and one["execution"]["world_size"] == 1
    # rank 0's share is the split's first block: the test samples (qualitative grid) are the same images
    names = [np.load(pair.runs[n].parent / "samples.npz")["names"].tolist() for n in (1, 2)]
    assert names[0] == names[1] and len(names[0]) == 3

    # independent of the model: the rows of the confusion matrix count each GT class over the 5 test images once
    cfg = compose([a for a in _args(pair.root, tiny, "out1")])
    dm = instantiate(cfg.data)
    labels = np.concatenate([b["label"].numpy().ravel() for b in dm.test_dataloader()])
    assert labels.size == ODD_TEST_SPLIT * 32 * 32
    gt = np.bincount(labels[labels != int(cfg.ignore_index)], minlength=int(cfg.num_classes))
    assert np.asarray(two["test"]["confusion_matrix"]).sum(axis=1).tolist() == gt.tolist()


def test_a_result_made_with_another_process_count_is_not_reused(pair, tiny):
    """The same command with trainer.devices=2 into the 1-process run's folder: refused, nothing touched."""
    before = pair.runs[1].read_bytes()
    res = _cli(_args(pair.root, tiny, "out1", "trainer.devices=2"), pair.root / "log_refused.txt")
    assert res.returncode == 2, res.out[-4000:]
    assert "config error" in res.out and "trainer.devices" in res.out and "retrain=true" in res.out
    assert "1 process" in res.out and "2 processes" in res.out, res.out[-2000:]
    assert pair.runs[1].read_bytes() == before


def test_a_result_made_with_another_precision_is_not_reused(pair, tiny):
    before = pair.runs[1].read_bytes()
    res = _cli(_args(pair.root, tiny, "out1", "trainer.devices=1", "trainer.precision=64-true"),
               pair.root / "log_precision.txt")
    assert res.returncode == 2, res.out[-4000:]
    assert "trainer.precision" in res.out and "32-true" in res.out and "64-true" in res.out
    assert pair.runs[1].read_bytes() == before

    # the same settings are reused as before (the summary says so)
    res = _cli(_args(pair.root, tiny, "out1", "trainer.devices=1"), pair.root / "log_reused.txt")
    assert res.returncode == 0 and "finished earlier" in res.out, res.out[-4000:]
    assert pair.runs[1].read_bytes() == before


def test_a_result_without_an_execution_record_is_judged_by_its_config(tmp_path, tiny_cfg):
    """results.json written before the record existed: the run folder's config.yaml says how it was made."""
    from ulrzoo.config.validation import ConfigError
    from ulrzoo.train.run import execute

    cfg, over = tiny_cfg("pp", "deeplab", tmp_path, "trainer.devices=2")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "results.json").write_text(json.dumps({"run": {"dir": str(run_dir)}, "test": {}}))
    (run_dir / "config.yaml").write_text("trainer:\n  accelerator: cpu\n  devices: 1\n  precision: 32-true\n")
    with pytest.raises(ConfigError, match=r"1 process at .*2 processes at .*trainer.devices.*retrain=true"):
        execute(cfg, run_dir, over)
    assert not (tmp_path / "cache").exists()  # refused before any stage


@pytest.mark.parametrize("world", [2, 3, 4])
@pytest.mark.parametrize("split", ["val", "test"])
def test_evaluation_shares_cover_every_image_once(world, split):
    """The val/test loaders a DDP rank gets: disjoint shares, together every image exactly once (67 items)."""
    import functools

    from ulrzoo.data.datamodule import ULRDataModule
    from ulrzoo.data.degrade import Degradation
    from ulrzoo.data.synthetic import SyntheticScenes

    factory = functools.partial(SyntheticScenes, hr_size=16, seed=0)
    seen = []
    for rank in range(world):
        dm = ULRDataModule(factory, {"train": 2, "val": 67, "test": 67}, Degradation(8), batch_size=4)
        dm.trainer = SimpleNamespace(world_size=world, global_rank=rank)
        loader = dm.val_dataloader() if split == "val" else dm.test_dataloader()
        names = [n for b in loader for n in b["name"]]
        assert len(names) == len(loader.sampler) and len(loader) == -(-len(names) // 4)
        seen += names
    assert sorted(seen) == sorted(dm.datasets[split][i]["name"] for i in range(67))
    assert len(set(seen)) == 67


def test_more_processes_than_evaluation_images_is_refused():
    """A rank with no test image would skip the test epoch and leave the others waiting for its metrics."""
    import functools

    from ulrzoo.data.datamodule import ULRDataModule
    from ulrzoo.data.degrade import Degradation
    from ulrzoo.data.synthetic import SyntheticScenes

    dm = ULRDataModule(functools.partial(SyntheticScenes, hr_size=16, seed=0), {"train": 2, "test": 3},
                       Degradation(8))
    dm.trainer = SimpleNamespace(world_size=4, global_rank=0)
    with pytest.raises(ValueError, match=r"test split has 3 images.*4 processes.*trainer.devices<=3"):
        dm.test_dataloader()


def test_a_test_split_smaller_than_the_process_count_is_a_config_error(tmp_path, tiny):
    """Through the CLI: one line before anything of the run trains or tests, not a hang or a traceback."""
    args = [a for a in _args(tmp_path, tiny, "out", "trainer.devices=3") if not a.startswith("data.splits.test=")]
    res = _cli(args + ["data.splits.test=2"], tmp_path / "log.txt")
    assert res.returncode == 2, res.out[-4000:]
    assert "config error: the test split has 2 images but the trainer runs 3 processes" in res.out
    assert "Traceback" not in res.out and not list((tmp_path / "out").glob("**/results.json"))


def test_retrain_replaces_a_result_made_otherwise(pair, tiny):
    """The refusal's remedy: retrain=true runs again with the settings asked for and records them."""
    import shutil

    shutil.copytree(pair.root / "out1", pair.root / "out3")
    res = _cli(_args(pair.root, tiny, "out3", "trainer.devices=2", "retrain=true"), pair.root / "log_retrain.txt")
    assert res.returncode == 0, res.out[-4000:]
    one, again = json.loads(pair.runs[1].read_text()), json.loads(_results_path(res.out).read_text())
    assert _results_path(res.out).is_relative_to(pair.root / "out3")
    assert again["execution"]["world_size"] == 2 and again["test"]["images"] == ODD_TEST_SPLIT
    assert again["test"]["confusion_matrix"] == one["test"]["confusion_matrix"]


def test_settings_this_machine_cannot_run_are_read_as_written():
    """A GPU run's settings judged on a machine that cannot build that Trainer: the counts as written, the
    short precision names as Lightning itself resolves them on CPU (the reference)."""
    import warnings

    from ulrzoo.train.run import requested_execution

    asked = requested_execution({"accelerator": "gpu", "devices": 8, "num_nodes": 2, "precision": "bf16"})
    assert asked["world_size"] == 16 and asked["precision"] == "bf16-mixed"
    import torch

    if not torch.cuda.is_available():   # "auto" GPUs of a machine without any: unknown, so never compared
        assert requested_execution({"accelerator": "gpu", "devices": "auto"})["world_size"] is None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # Lightning's note that the short names are historical
        for short in ("32", "64", "bf16"):
            lightning = requested_execution({"accelerator": "cpu", "devices": 1, "precision": short})["precision"]
            written = requested_execution({"accelerator": "gpu", "devices": 99, "precision": short})["precision"]
            assert written == lightning, short
