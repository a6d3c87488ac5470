"""The zoo sweeps: each sweep file's jobs, the sweeper and its Hydra wiring, the launchers, one real multirun."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from hydra.core.plugins import Plugins
from hydra.plugins.search_path_plugin import SearchPathPlugin
from hydra.plugins.sweeper import Sweeper

from ulrzoo.config.compose import SWEEPS_DIR
from ulrzoo.config.validation import CONF_DIR
from ulrzoo.train.loggers import wandb_names
from ulrzoo.train.sweeper import DDPInSweepError, device_count, entry_overrides, expand_jobs, refuse_ddp
from ulrzoo.zoo.registry import ZooError, entries_in, get_entry

SWEEPS = {  # the entries each sweep runs, as the brief and the paper's tables define them
    "table3": [e.name for e in entries_in("table3")],
    "ablations": ["ours", "ours-wo-sad", "ours-wo-afe"],
    "alpha": ["ours-alpha0.1", "ours", "ours-alpha0.5", "ours-alpha0.7"],
    "resolution": ["ours-8", "ours", "ours-32", "pp384-sam"],
    "ours_backbones": ["ours", "ours-df", "ours-sam"],
    "boundary": ["ours", "ours-boundary", "ours-df", "ours-boundary-df"],
    "privacy": ["ours-8", "ours", "ours-32"],
    "nav": ["fjl-deep", "mmtseg-df", "ours", "pp384-sam"],
    "claims": ["ours", "fjl-deep", "ours-wo-sad", "ours-wo-afe"],
    "distill": ["ours", "ours-native", "ours-distilled"],
    "sam_heads": [n for row in ("pp384-sam", "pp-sam", "srpp-sam", "mmtsr-sam", "mmtseg-sam", "fjl-sam")
                  for n in (row, f"{row}-dec")],
}


def _compose(overrides: list[str]):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=overrides, return_hydra_config=True)


def _env() -> dict:
    return {**os.environ, "WANDB_MODE": "disabled"}


def test_plugins_are_discovered():
    found = {f"{c.__module__}.{c.__name__}" for c in Plugins.instance().discover(Sweeper)}
    assert "hydra_plugins.ulrzoo_plugins.ZooSweeper" in found
    paths = {f"{c.__module__}.{c.__name__}" for c in Plugins.instance().discover(SearchPathPlugin)}
    assert "hydra_plugins.ulrzoo_plugins.UlrzooSweepsSearchPath" in paths


@pytest.mark.parametrize("sweep", sorted(SWEEPS))
def test_sweep_file_sets_the_zoo_sweeper_and_its_entries(sweep):
    assert (SWEEPS_DIR / "sweep" / f"{sweep}.yaml").is_file()
    cfg = _compose([f"+sweep={sweep}"])
    assert cfg.hydra.sweeper._target_ == "hydra_plugins.ulrzoo_plugins.ZooSweeper"
    assert list(cfg.hydra.sweeper.entries) == SWEEPS[sweep] and cfg.sweep.name == sweep
    assert cfg.logger.wandb.group == sweep


def test_every_sweep_file_is_tested():
    assert sorted(p.stem for p in (SWEEPS_DIR / "sweep").glob("*.yaml")) == sorted(SWEEPS)
    assert len(SWEEPS["table3"]) == 21


@pytest.mark.parametrize("sweep", sorted(SWEEPS))
def test_jobs_are_entries_times_the_command_line_grid(sweep):
    grid = ["seed=0,1", "optim.lr=0.001,0.003", "scale=quick"]
    expected = [[*get_entry(name).overrides, f"zoo={name}", f"seed={seed}", f"optim.lr={lr}", "scale=quick"]
                for name, seed, lr in itertools.product(SWEEPS[sweep], ("0", "1"), ("0.001", "0.003"))]
    assert expand_jobs(SWEEPS[sweep], grid) == expected


def test_a_command_line_override_of_an_entry_key_wins_in_place():
    jobs = expand_jobs(SWEEPS["ablations"], ["disc=sad", "seed=4"])
    assert jobs == [
        ["+pipeline=ours", "+seg=deeplab", "zoo=ours", "disc=sad", "seed=4"],
        ["+pipeline=ours", "+seg=deeplab", "disc=sad", "zoo=ours-wo-sad", "seed=4"],   # disc=rgb replaced
        ["+pipeline=ours", "+seg=deeplab", "afe=vgg", "zoo=ours-wo-afe", "disc=sad", "seed=4"],
    ]
    assert entry_overrides(get_entry("fjl-df"), ["seg=sam"]) == ["+pipeline=fjl", "+seg=sam", "zoo=fjl-df"]


def test_expansion_errors_are_clear():
    with pytest.raises(ZooError, match="no entries"):
        expand_jobs([], ["seed=0"])
    with pytest.raises(ZooError, match="Did you mean ours-32"):
        expand_jobs(["ours", "ours-23"])
    with pytest.raises(ZooError, match=r"\['ours'\] more than once"):
        expand_jobs(["ours", "ours-8", "ours"])


def test_job_folders_and_wandb_names():
    over = ["+sweep=alpha", "paths.output_dir=/runs",
            *entry_overrides(get_entry("ours-alpha0.1"), ["seed=2", "optim.lr=0.001", "scale=quick"])]
    cfg = _compose(over)
    HydraConfig.instance().set_config(cfg)
    try:
        assert cfg.hydra.sweep.dir.startswith("/runs/sweeps/alpha/")
        assert cfg.hydra.sweep.subdir == "ours-alpha0.1-quick-seed2/optim.lr=0.001"   # only what the entry lacks
        assert wandb_names(cfg) == ("alpha", "ours-alpha0.1-quick-seed2/optim.lr=0.001")
    finally:
        HydraConfig.instance().cfg = None
    plain = _compose(["+pipeline=ours", "+seg=deeplab", "seed=1", "zoo=ours-wo-afe", "afe=vgg"])
    assert wandb_names(plain) == ("ours-wo-afe-quick", "ours-wo-afe-quick-seed1")   # a zoo run outside a sweep
    plain = _compose(["+pipeline=fjl", "+seg=sam"])
    assert wandb_names(plain) == ("fjl-sam-quick", "fjl-sam-quick-seed0")


def test_device_counts_and_the_ddp_refusal():
    cpu, gpu = {"accelerator": "cpu"}, {"accelerator": "gpu"}
    cases = [(1, cpu, 1), (2, gpu, 2), ([0, 1], gpu, 2), ([3], gpu, 1), ("0,1", gpu, 2), ("1", gpu, 1),
             ("auto", cpu, 1), ("auto", gpu, None), (-1, gpu, None)]
    for devices, trainer, count in cases:
        assert device_count({**trainer, "devices": devices}) == count, devices
    refuse_ddp(_compose(["+pipeline=pp", "+seg=deeplab"]), [])
    with pytest.raises(DDPInSweepError, match="single-run mode"):
        refuse_ddp(_compose(["+pipeline=pp", "+seg=deeplab", "trainer.devices=2"]), ["trainer.devices=2"])


def test_a_sweep_with_a_ddp_job_is_refused_before_anything_runs(tmp_path):
    args = ["-m", "+sweep=table3", "hydra.sweeper.entries=[pp-deep]", "trainer.devices=1,2",
            f"paths.cache_dir={tmp_path}/cache", f"paths.output_dir={tmp_path}/out"]
    proc = subprocess.run([sys.executable, "-m", "ulrzoo", *args], cwd=tmp_path, env=_env(), capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode != 0
    assert "trainer.devices=2" in proc.stderr and "single-run mode" in proc.stderr
    assert not (tmp_path / "cache").exists() and not (tmp_path / "out").exists()   # not even trainer.devices=1 ran


def test_slurm_preset_composes_with_its_documented_settings(monkeypatch):
    for var in ("PARTITION", "ACCOUNT", "QOS", "TIMEOUT_MIN", "CPUS", "MEM_GB", "MAX_PARALLEL"):
        monkeypatch.delenv(f"ULRZOO_SLURM_{var}", raising=False)
    launcher = _compose(["+sweep=table3", "hydra/launcher=ulrzoo_slurm"]).hydra.launcher
    assert launcher._target_ == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    assert (launcher.gpus_per_node, launcher.tasks_per_node, launcher.nodes) == (1, 1, 1)
    assert (launcher.partition, launcher.account, launcher.timeout_min) == ("gpu", None, 1440)
    assert (launcher.cpus_per_task, launcher.mem_gb, launcher.name) == (8, 64, "ulrzoo-table3")
    monkeypatch.setenv("ULRZOO_SLURM_PARTITION", "a100")
    monkeypatch.setenv("ULRZOO_SLURM_ACCOUNT", "lab42")
    monkeypatch.setenv("ULRZOO_SLURM_TIMEOUT_MIN", "90")
    monkeypatch.setenv("ULRZOO_SLURM_MEM_GB", "32")
    launcher = _compose(["hydra/launcher=ulrzoo_slurm", "hydra.launcher.cpus_per_task=4"]).hydra.launcher
    assert (launcher.partition, launcher.account, launcher.timeout_min, launcher.mem_gb) == ("a100", "lab42", 90, 32)
    assert isinstance(launcher.timeout_min, int) and launcher.cpus_per_task == 4


def test_a_sweep_file_is_found_from_any_directory(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "ulrzoo", "+sweep=resolution", "+pipeline=pp", "+seg=deeplab",
                           "--cfg", "hydra"], cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "hydra_plugins.ulrzoo_plugins.ZooSweeper" in proc.stdout
    assert "- ours-8" in proc.stdout and "- pp384-sam" in proc.stdout


def test_a_joblib_multirun_shares_the_stage_and_trains_it_once(tmp_path, tiny):
    over = [o for o in tiny(tmp_path) if not o.startswith("disc.")]   # neither entry has a discriminator
    args = ["-m", "+sweep=table3", "hydra.sweeper.entries=[pp-deep,srpp-deep]", "hydra/launcher=joblib",
            "hydra.launcher.n_jobs=2", *over]
    proc = subprocess.run([sys.executable, "-m", "ulrzoo", *args], cwd=tmp_path, env=_env(), capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Joblib.Parallel(n_jobs=2" in proc.stdout + proc.stderr
    sweep_dirs = list((tmp_path / "out" / "sweeps" / "table3").iterdir())
    assert len(sweep_dirs) == 1 and (sweep_dirs[0] / "multirun.yaml").is_file()
    results = {}
    for name in ("pp-deep", "srpp-deep"):
        found = list((sweep_dirs[0] / f"{name}-quick-seed0").glob("**/results.json"))
        assert len(found) == 1, name
        results[name] = json.loads(found[0].read_text())
        assert results[name]["run"]["zoo"] == name
    seg_stages = [r["stages"]["seg"] for r in results.values()]
    assert seg_stages[0]["name"] == seg_stages[1]["name"] == "hr_seg"
    assert seg_stages[0]["key"] == seg_stages[1]["key"]
    assert sorted(s["status"] for s in seg_stages) == ["reused", "trained"]
    assert len(list((tmp_path / "cache").glob("hr_seg-*/stage.json"))) == 1


_RECORDING_SWEEP = """
import json, subprocess, sys
calls = []
def record(cmd):  # the steps after the jobs: recorded instead of run (their commands are tested elsewhere)
    calls.append([str(c) for c in cmd[2:]])
    return 0
subprocess.call = record  # the sweeper's subprocess.call (importing ulrzoo.train.sweeper before Hydra's plugin
from ulrzoo.cli import main  # scan would make the scan re-run basic_sweeper under its subclass)
status = main(sys.argv[2:])
with open(sys.argv[1], "w") as f:
    json.dump(calls, f)
sys.exit(status)
"""


def test_the_nav_and_privacy_steps_get_the_jobs_run_folders(tmp_path, tiny):
    """The real multirun path (Hydra's launcher, cli's return value, JobReturn, job_folder): every ckpt= the
    steps after the jobs are handed is a job's own run folder, never the working directory."""
    over = [o for o in tiny(tmp_path) if not o.startswith("disc.")]
    calls = tmp_path / "calls.json"
    args = ["-m", "+sweep=nav", "hydra.sweeper.entries=[pp-deep]", "hydra.sweeper.params.data=synthetic",
            "+hydra.sweeper.privacy={attack_lr_sizes:[]}", *over]
    proc = subprocess.run([sys.executable, "-c", _RECORDING_SWEEP, str(calls), *args], cwd=tmp_path, env=_env(),
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    [sweep_dir] = (tmp_path / "out" / "sweeps" / "nav").iterdir()
    [job] = [p.parent for p in (sweep_dir / "pp-deep-nav-seed0").glob("**/results.json")]
    assert json.loads((job / "results.json").read_text())["run"]["dir"] == str(job)
    privacy, nav = json.loads(calls.read_text())
    assert privacy[:2] == ["ulrzoo", "privacy"] and nav[:3] == ["ulrzoo", "nav", "evaluate"]
    for step in (privacy, nav):
        assert [a for a in step if a.startswith("ckpt=") and a != "ckpt=oracle"] == [f"ckpt={job}"], step
    assert f"out={sweep_dir / 'nav'}" in nav and f"out={sweep_dir / 'privacy'}" in privacy


def test_a_ddp_job_in_a_sweep_is_one_config_error_line(tmp_path):
    args = ["-m", "+sweep=table3", "hydra.sweeper.entries=[pp-deep]", "trainer.devices=2",
            f"paths.cache_dir={tmp_path}/cache", f"paths.output_dir={tmp_path}/out"]
    proc = subprocess.run([sys.executable, "-m", "ulrzoo", *args], cwd=tmp_path, env=_env(), capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("config error: sweep job [") and "single-run mode" in lines[0]
    assert "Traceback" not in proc.stdout + proc.stderr and "HYDRA_FULL_ERROR" not in proc.stderr


def test_failed_jobs_end_the_sweep_in_one_line_or_their_traceback(capsys):
    from hydra.core.utils import JobReturn, JobStatus

    from ulrzoo.config.validation import ConfigError
    from ulrzoo.train.sweeper import check_jobs

    def job(overrides, value=None, status=JobStatus.COMPLETED):
        ret = JobReturn(overrides=overrides, status=status)
        ret._return_value = value
        return ret

    check_jobs([job(["seed=0"], {"run": {"dir": "x"}})])   # all finished: nothing to say
    bad = job(["seed=1"], ConfigError("scale.hr=abc: must be an integer"), JobStatus.FAILED)
    with pytest.raises(SystemExit) as stopped:
        check_jobs([job(["seed=0"], {}), bad])
    assert stopped.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "error: 1 of 2 sweep jobs failed (each job's error is above): [seed=1]"]
    crash = job(["seed=2"], RuntimeError("a bug"), JobStatus.FAILED)
    with pytest.raises(RuntimeError, match="a bug"):   # not one of the one-line kinds: its traceback stays
        check_jobs([bad, crash])


def test_the_claims_and_distill_sweeps_carry_their_seeds_and_scale():
    from ulrzoo.report.claims import MAX_SEEDS, seeds_needed

    claims = _compose(["+sweep=claims"]).hydra.sweeper.params
    # every seed the power computation asks for, up to the cap: Ours vs Ours w/o SAD's 3-seed spread (.0139)
    # needs more than the cap, so the sweep runs the cap
    assert seeds_needed(0.0139) > MAX_SEEDS and claims.seed == ",".join(map(str, range(MAX_SEEDS)))
    distill = _compose(["+sweep=distill"]).hydra.sweeper.params
    assert distill.scale == "medium" and distill.seed == "0,1,2"
    # one seed from the command line replaces the sweep's list (the way to run the claims a seed at a time)
    assert expand_jobs(SWEEPS["claims"], [f"seed={claims.seed}", "seed=3"])[0][-1] == "seed=3"
