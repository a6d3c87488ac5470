"""A whole run end to end at a tiny size: stages, fit, best checkpoint, test, outputs, reuse, resume."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ulrzoo.config.validation import ConfigError
from ulrzoo.core.io import CorruptFileError, safe_torch_load
from ulrzoo.train.run import execute


def test_fjl_run_writes_everything_and_reuses_stages(tmp_path, tiny_cfg):
    cfg, over = tiny_cfg("fjl", "deeplab", tmp_path)
    run_dir = tmp_path / "run-fjl"
    res = execute(cfg, run_dir, over)

    for name in ("config.yaml", "results.json", "qualitative.png", "weights.pt", "checkpoints/best.ckpt",
                 "checkpoints/last.ckpt"):
        assert (run_dir / name).is_file(), name
    assert list((run_dir / "logs" / "csv").glob("version_*/metrics.csv"))
    on_disk = json.loads((run_dir / "results.json").read_text())
    assert on_disk["test"]["mIoU"] == res["test"]["mIoU"] and 0 <= res["test"]["mIoU"] <= 1
    assert len(res["test"]["per_class_iou"]) == 14 and res["prior"]["mIoU"] is not None
    for key in ("ARI", "covering", "BF", "psnr", "ssim", "MPICD"):
        assert isinstance(res["test"][key], float), key
    assert res["test"]["lpips"] is None and "lpips" in res["test"]["image_metric_notes"]  # no weights: null + why
    assert res["test"]["scored_image"] == "the SR network's output"
    eff = res["efficiency"]
    assert eff["seconds_per_image"] > 0 and eff["flops_per_image"] > 0 and eff["device"] == "cpu"
    assert res["params"]["trainable"] == res["params"]["total"] > 0  # FJL trains SR and DeepLab whole
    assert {p: s["name"] for p, s in res["stages"].items()} == {"sr": "sr_pretrain", "seg": "hr_seg"}
    assert all(s["status"] == "trained" for s in res["stages"].values())
    assert res["val"]["best"] == pytest.approx(max(_val_mious(run_dir)))
    best = safe_torch_load(run_dir / "checkpoints" / "best.ckpt")
    assert not any(k.startswith("afe.") for k in best["state_dict"])  # frozen extractor is not stored
    assert "resolved" not in (run_dir / "config.yaml").read_text() and "${" not in (run_dir / "config.yaml").read_text()

    # another pipeline with the same data/backbone/seed reuses both stages
    cfg2, over2 = tiny_cfg("mmt_seg", "deeplab", tmp_path)
    res2 = execute(cfg2, tmp_path / "run-mmt_seg", over2)
    assert [s["status"] for s in res2["stages"].values()] == ["reused", "reused"]
    assert {s["key"] for s in res2["stages"].values()} == {s["key"] for s in res["stages"].values()}

    # a finished run is not retrained
    mtime = (run_dir / "results.json").stat().st_mtime_ns
    again = execute(cfg, run_dir, over)
    assert again.get("reused") and (run_dir / "results.json").stat().st_mtime_ns == mtime


def _val_mious(run_dir: Path) -> list[float]:
    import csv

    out = []
    for path in (run_dir / "logs" / "csv").glob("version_*/metrics.csv"):
        with open(path) as f:
            out += [float(r["val/mIoU"]) for r in csv.DictReader(f) if r.get("val/mIoU")]
    return out


def test_pp_only_tests(tmp_path, tiny_cfg):
    cfg, over = tiny_cfg("pp", "sam", tmp_path)
    res = execute(cfg, tmp_path / "run-pp", over)
    assert res["wall_seconds"]["fit"] < 1 and res["checkpoints"]["best"] is None
    assert list(res["stages"]) == ["seg"] and res["params"]["trainable"] == 0 < res["params"]["total"]
    assert res["test"]["scored_image"].startswith("the bicubic upsampling")


def test_corrupt_last_checkpoint_is_reported_not_overwritten(tmp_path, tiny_cfg):
    cfg, over = tiny_cfg("hr_seg", "deeplab", tmp_path)
    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "checkpoints" / "last.ckpt").write_bytes(b"not a checkpoint")
    with pytest.raises(CorruptFileError, match="last.ckpt"):
        execute(cfg, run_dir, over)
    assert (run_dir / "checkpoints" / "last.ckpt").read_bytes() == b"not a checkpoint"


def _cli(args: list[str], log: Path, unset: tuple[str, ...] = (), **kw) -> subprocess.Popen:
    """The CLI in a subprocess, its output to a file (a full pipe would block it), without the ``unset``
    environment variables."""
    env = {k: v for k, v in os.environ.items() if k not in unset} | {"WANDB_MODE": "disabled"}
    return subprocess.Popen([sys.executable, "-m", "ulrzoo", *args], env=env, stdout=open(log, "w"),
                            stderr=subprocess.STDOUT, text=True, **kw)


def test_main_command_prints_summary_and_results_path(tmp_path, tiny):
    args = ["+pipeline=fjl", "+seg=sam"] + tiny(tmp_path)
    proc = _cli(args, tmp_path / "log.txt")
    proc.wait(timeout=600)
    out = (tmp_path / "log.txt").read_text()
    assert proc.returncode == 0, out
    last = out.strip().splitlines()[-1]
    assert last.startswith("results: ")
    results = json.loads(Path(last.removeprefix("results: ")).read_text())
    assert results["run"]["pipeline"] == "fjl" and results["run"]["seg"] == "sam"
    assert "location prior" in out and "mIoU" in out and "sr_pretrain" in out and "hr_seg" in out
    run_dir = Path(results["run"]["dir"])
    assert run_dir.is_relative_to(tmp_path / "out") and (run_dir / "config.yaml").is_file()


def test_resume_after_kill(tmp_path, tiny):
    """kill -9 in the middle of training, rerun the same command: it resumes from last.ckpt and finishes.

    The command runs a stage by name, so it trains in the stage cache (as for any run that needs it) and the
    run folder shows the finished stage."""
    args = ["+pipeline=hr_seg", "+seg=deeplab"] + [o for o in tiny(tmp_path) if not o.startswith("disc.")] + [
        "scale.epochs.hr_seg=6", "scale.limit_train_batches=4", "checkpoint.every_n_train_steps=1"]
    proc = _cli(args, tmp_path / "log1.txt", start_new_session=True)
    ckpts = tmp_path / "cache"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        found = list(ckpts.glob("**/checkpoints/last.ckpt"))
        if found and safe_torch_load(found[0])["global_step"] >= 6:
            break
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    last = list(ckpts.glob("**/checkpoints/last.ckpt"))[0]
    step_before = safe_torch_load(last)["global_step"]        # loads: the kill left no torn file
    assert 0 < step_before < 24 and not (last.parent.parent / "results.json").exists()

    proc = _cli(args, tmp_path / "log2.txt")
    proc.wait(timeout=600)
    out = (tmp_path / "log2.txt").read_text()
    assert proc.returncode == 0, out
    assert "Restored" in out or "resum" in out.lower()
    results = json.loads((last.parent.parent / "results.json").read_text())
    assert safe_torch_load(last)["global_step"] == 24 and results["test"]["mIoU"] is not None
    assert len(list((last.parent.parent / "logs" / "csv").glob("version_*"))) == 2   # first logs kept
    shown = json.loads(next((tmp_path / "out" / "runs" / "hr_seg-deeplab").glob("**/results.json")).read_text())
    assert shown["test"] == results["test"] and shown["stage"]["dir"] == str(last.parent.parent)
    assert shown["run"]["overrides"] == args


def test_ddp_on_two_cpu_processes(tmp_path, tiny):
    """trainer.devices=2 runs DDP (gloo on CPU); the test metrics cover both ranks' shares."""
    args = ["+pipeline=mmt_seg", "+seg=deeplab", "trainer.devices=2", "scale.epochs.joint=2"] + tiny(tmp_path)
    args = [a for a in args if not a.startswith("disc.")]
    proc = _cli(args, tmp_path / "log.txt")
    proc.wait(timeout=600)
    out = (tmp_path / "log.txt").read_text()
    assert proc.returncode == 0, out
    assert "GLOBAL_RANK: 1, MEMBER: 2/2" in out
    results = json.loads(Path(out.strip().splitlines()[-1].removeprefix("results: ")).read_text())
    assert results["test"]["images"] == 4 and results["run"]["pipeline"] == "mmt_seg"


@pytest.mark.slow
def test_main_command_at_the_default_quick_scale(tmp_path):
    """The README's main command as a newcomer runs it (13 minutes on a 2-core EPYC, 2026-12-21): `pytest -m slow`. Under
    the quick recipe it learns the big furniture too: over seeds 0-2 (2026-12-18) each of bed, chair, sofa and
    table scored .10 or more (the lowest: table .100 at seed 1; at seed 0, the default, .137 or more); the recipe
    before it had each <= .002. Another CPU's rounding moves the training like another seed does, so the bars
    sit below those minima."""
    # As a newcomer runs it: on every core, not under the one thread per xdist worker of tests/conftest.py (with
    # one thread it needed about 920 s on a 2-core EPYC, past the old 900 s limit, alone at the end of the slow
    # suite). The timeout only guards against a hang; speed is the benchmarks' business.
    proc = _cli(["+pipeline=fjl", "+seg=sam", f"paths.cache_dir={tmp_path}/cache", f"paths.output_dir={tmp_path}/out"],
                tmp_path / "log.txt", unset=("OMP_NUM_THREADS",))
    proc.wait(timeout=2400)
    out = (tmp_path / "log.txt").read_text()
    assert proc.returncode == 0, out[-3000:]
    results = json.loads(Path(out.strip().splitlines()[-1].removeprefix("results: ")).read_text())
    assert results["test"]["images"] == 67 and results["test"]["mIoU"] > results["prior"]["mIoU"]
    iou = dict(zip(results["test"]["class_names"], results["test"]["per_class_iou"]))
    bars = {"bed": 0.07, "chair": 0.07, "sofa": 0.07, "table": 0.07}
    assert {name: iou[name] for name, bar in bars.items() if iou[name] <= bar} == {}


def test_a_stage_run_by_name_goes_through_the_stage_cache(tmp_path, caplog, tiny_cfg):
    """PP-384 is `+pipeline=hr_seg`: asking for it trains the stage once, in the cache, for every later run."""
    caplog.set_level(logging.INFO, logger="ulrzoo")   # the stage cache's status messages (INFO)
    from ulrzoo.inference.checkpoint import load_checkpoint
    from ulrzoo.train.run import main

    cfg, over = tiny_cfg("hr_seg", "deeplab", tmp_path, "zoo=pp384-deep")
    over = [o for o in over if not o.startswith("disc.")]   # tiny()'s disc sizes: hr_seg has no discriminator
    shown = main(cfg, over, tmp_path / "runs" / "pp384")
    assert shown["stage"]["status"] == "trained" and shown["run"]["zoo"] == "pp384-deep"
    stage_dir = Path(shown["stage"]["dir"])
    assert stage_dir.parent == tmp_path / "cache" and (stage_dir / "stage.json").is_file()
    assert shown["test"] == json.loads((stage_dir / "results.json").read_text())["test"]
    assert not (tmp_path / "runs" / "pp384" / "checkpoints").exists()      # trained once, where the stages live
    assert (tmp_path / "runs" / "pp384" / "samples.npz").read_bytes() == (stage_dir / "samples.npz").read_bytes()
    assert load_checkpoint(tmp_path / "runs" / "pp384").path == stage_dir / "weights.pt"

    cfg, over = tiny_cfg("pp", "deeplab", tmp_path)
    pp = main(cfg, over, tmp_path / "runs" / "pp")
    assert pp["stages"]["seg"]["status"] == "reused" and pp["stages"]["seg"]["key"] == shown["stage"]["key"]
    assert "reusing" in caplog.text   # the stage cache says so (logging: Hydra's job log and console)

    cfg, over = tiny_cfg("hr_seg", "deeplab", tmp_path, "disc=rgb")   # a part the stage never builds
    over = [o for o in over if not o.startswith("disc.")]
    with pytest.raises(ConfigError, match="disc=rgb.*scale.epochs.hr_seg"):
        main(cfg, over, tmp_path / "runs" / "other")


def test_the_l1_only_sr_pretraining_of_fidelity_md_runs_with_its_weights(tmp_path, tiny_cfg):
    """docs/FIDELITY.md's L1-only phase, `+pipeline=sr_pretrain +seg=deeplab pipeline.weights.l1=1.0
    pipeline.weights.percep=0 pipeline.weights.adv=0`: a stage run by name takes its own recipe's settings
    (they are in its cache key), so the cached stage is trained with them, under a key of its own."""
    from omegaconf import OmegaConf

    from ulrzoo.config.plan import Plan, stage_key, stage_overrides
    from ulrzoo.config.validation import compose
    from ulrzoo.train.run import main

    l1_only = ["pipeline.weights.l1=1.0", "pipeline.weights.percep=0", "pipeline.weights.adv=0"]
    cfg, over = tiny_cfg("sr_pretrain", "deeplab", tmp_path, *l1_only)
    shown = main(cfg, over, tmp_path / "runs" / "l1")
    stage = json.loads((Path(shown["stage"]["dir"]) / "stage.json").read_text())
    assert stage["config"]["pipeline"]["weights"] == {"l1": 1.0, "percep": 0, "adv": 0}
    assert not Plan.from_config(OmegaConf.create(stage["config"])).builds("disc")   # adv=0: no discriminator
    default = stage_key(compose(stage_overrides([o for o in over if o not in l1_only], "sr_pretrain")))
    assert shown["stage"]["key"] != default   # the default stage (what SR pipelines start from) is another
    # a run that merely needs the stage keeps its pipeline.* for itself
    assert not any(o.startswith("pipeline.") for o in stage_overrides(["+pipeline=fjl", *l1_only], "sr_pretrain"))
