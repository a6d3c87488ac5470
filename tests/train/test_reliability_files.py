"""Issue #14, files, paths and messages: each case as a user meets it, through the CLI where it can be.

4  eval's default folder is one per (model file, data); a results.json of another model/data is kept.
9  a run folder loads only its own weights (a copy without weights.pt is refused, naming both paths);
   a stage run's folder finds its weights in the stage cache, relative paths included.
10 load errors never pass on torch's "weights_only=False" advice; predict/eval get a model-file hint.
11 predict with out = the input folder never predicts its own outputs; an unwritable out is one line.
12 a label of another size than its image names both files, with their roles and full paths.
14 the atomic writer keeps the umask (0o644 under 022, 0o600 under 077).
15 prepare refuses an existing out= before it opens and checksums the source.

One tiny real run (FJL x DeepLab, 32 px), trained under umask 022, is shared by the file.
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import stat
import subprocess
import sys

import numpy as np
import pytest
import torch
from PIL import Image

from ulrzoo.config.eval_data import eval_config
from ulrzoo.config.validation import compose
from ulrzoo.core.io import CorruptFileError, atomic_torch_save, safe_torch_load
from ulrzoo.data.cache import read_manifest
from ulrzoo.data.folder import FolderDataError, FolderScenes
from ulrzoo.data.preparation import prepare
from ulrzoo.inference.checkpoint import load_checkpoint
from ulrzoo.train.callbacks import AtomicCheckpointIO
from ulrzoo.train.run import execute, stage_as_run

from helpers.paths import REPO
from helpers.sunrgbd_sources import CROP, write_dformer

# root ignores file modes; without these capabilities it meets a read-only folder as any user does
_DROP_DAC = ["setpriv", "--inh-caps=-dac_override,-dac_read_search",
             "--bounding-set=-dac_override,-dac_read_search", "--"]


def cli(module: str, *args, umask: int | None = None, as_user: bool = False, cwd=REPO, timeout: int = 300):
    """Run `python -m module args...` as a user would (optionally under a umask, without root's override)."""
    cmd = [sys.executable, "-m", *module.split(), *map(str, args)]
    if as_user and os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("running as root without setpriv: a read-only folder cannot be made read-only here")
        cmd = _DROP_DAC + cmd
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "OMP_NUM_THREADS": "1"},
                          preexec_fn=None if umask is None else (lambda: os.umask(umask)))


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def rgb(h: int, w: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def labelled_folder(root, n: int = 3, seed: int = 0, label_size=(32, 32)):
    """images/ and labels/ of n 32x32 frames with paper14 ids (0..13); returns (images, labels)."""
    images, labels = root / "images", root / "labels"
    images.mkdir(parents=True), labels.mkdir()
    rng = np.random.default_rng(seed)
    for i in range(n):
        Image.fromarray(rgb(32, 32, seed * 10 + i)).save(images / f"f{i}.png")
        Image.fromarray(rng.integers(0, 14, label_size[::-1], dtype=np.uint8)).save(labels / f"f{i}.png")
    return images, labels


@pytest.fixture(scope="module")
def trained(tmp_path_factory, tiny_cfg):
    root = tmp_path_factory.mktemp("run")
    cfg, over = tiny_cfg("fjl", "deeplab", root)
    old = os.umask(0o022)   # the most common umask: every file the run writes must come out 0o644
    try:
        execute(cfg, root / "run", over)
    finally:
        os.umask(old)
    return root / "run"


# ---------------------------------------------------------------- 14: the umask is kept
def test_a_runs_files_keep_the_umask(trained):
    for name in ("results.json", "weights.pt", "config.yaml", "checkpoints/last.ckpt"):
        assert mode(trained / name) == 0o644, name   # mkstemp's 0o600 before the fix


@pytest.mark.parametrize("umask, want", [(0o022, 0o644), (0o077, 0o600)])
def test_prepare_and_predict_files_keep_the_umask(trained, tmp_path, umask, want):
    src, out = tmp_path / "src", tmp_path / "cache"
    write_dformer(src, depth=False)
    done = cli("ulrzoo prepare", "sunrgbd", f"src={src}", f"out={out}", f"size={CROP}", umask=umask)
    assert done.returncode == 0, done.stderr
    assert mode(out / "manifest.json") == want and mode(out / "test" / "names.txt") == want
    assert mode(out / "test" / "rgb.npy") == want   # numpy's plain open: the reference for "keeps the umask"
    Image.fromarray(rgb(40, 48)).save(tmp_path / "x.png")
    done = cli("ulrzoo predict", f"ckpt={trained}", f"input={tmp_path / 'x.png'}", f"out={tmp_path / 'p'}",
               "device=cpu", umask=umask)
    assert done.returncode == 0, done.stderr
    assert mode(tmp_path / "p" / "x_pred.png") == want and mode(tmp_path / "p" / "x_vis.png") == want


# ---------------------------------------------------------------- 4: one eval folder per (model, data)
def test_eval_folders_are_unique_per_model_and_data_and_others_results_are_kept(trained, tmp_path):
    images_a, labels_a = labelled_folder(tmp_path / "a", seed=1)
    images_b, labels_b = labelled_folder(tmp_path / "b", seed=2)
    # a second checkpoint of the same run (same pipeline, backbone, scale, seed: the old folder name)
    obj = dict(safe_torch_load(trained / "weights.pt"))
    obj["seg"] = {k: v + 0.05 if v.is_floating_point() else v for k, v in obj["seg"].items()}
    other = atomic_torch_save(tmp_path / "other.pt", obj)

    def ev(ckpt, images, labels, *extra, umask=0o022):
        return cli("ulrzoo eval", f"ckpt={ckpt}", "data=folder", f"data.images={images}", f"data.labels={labels}",
                   f"paths.output_dir={tmp_path / 'out'}", "device=cpu", *extra, umask=umask)

    def results_of(done):
        assert done.returncode == 0, done.stderr
        path = pathlib.Path(done.stdout.strip().splitlines()[-1].removeprefix("results: "))
        return path, json.loads(path.read_text())

    first, r1 = results_of(ev(trained, images_a, labels_a))
    second, r2 = results_of(ev(other, images_a, labels_a))
    third, r3 = results_of(ev(trained, images_b, labels_b))
    assert len({first, second, third}) == 3      # before: all three wrote outputs/eval/fjl-deeplab-.../folder
    assert all(p.is_file() for p in (first, second, third))
    assert first.parent.parent == third.parent.parent and first.parent.parent != second.parent.parent
    assert r1["eval"]["model_sha256"] != r2["eval"]["model_sha256"]
    assert r1["eval"]["data_key"] == r2["eval"]["data_key"] != r3["eval"]["data_key"]
    assert first.parent.parent.name.startswith("fjl-deeplab-") and first.parent.name.startswith("folder-")
    assert mode(first) == 0o644                   # 14: under umask 022

    # an explicit out= holding another model's results: refused before anything is tested, kept as it was
    kept = first.read_text()
    refused = ev(other, images_a, labels_a, f"out={first.parent}")
    assert refused.returncode == 2 and "another model file" in refused.stderr and "force=true" in refused.stderr
    assert str(first) in refused.stderr and first.read_text() == kept
    forced = ev(other, images_a, labels_a, f"out={first.parent}", "force=true", umask=0o077)
    assert forced.returncode == 0, forced.stderr
    assert json.loads(first.read_text())["eval"]["model_sha256"] == r2["eval"]["model_sha256"]
    assert mode(first) == 0o600                   # 14: under umask 077
    # a run's own results.json is never an eval's to overwrite
    run_results = (trained / "results.json").read_text()
    into_run = ev(trained, images_a, labels_a, f"out={trained}")
    assert into_run.returncode == 2 and "not an eval's results" in into_run.stderr
    assert (trained / "results.json").read_text() == run_results


def test_data_identity_follows_the_label_map_and_folders_not_their_spelling(trained, tmp_path, monkeypatch):
    from ulrzoo.config.eval_data import data_key

    images, labels = labelled_folder(tmp_path / "a")
    model = load_checkpoint(trained)
    base = ["data=folder", f"data.images={images}", f"data.labels={labels}"]
    key = data_key(eval_config(model, base))
    assert data_key(eval_config(model, base + ["data.label_map=nyu40"])) != key
    assert data_key(eval_config(model, base + ["data.batch_size=7"])) == key   # speed only
    monkeypatch.chdir(tmp_path)
    assert data_key(eval_config(model, ["data=folder", "data.images=./a/images", "data.labels=./a/labels"])) == key


# ---------------------------------------------------------------- 9: a run folder loads only its own weights
def test_copied_run_folder_without_weights_is_refused_naming_both_paths(trained, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(trained, copy, ignore=shutil.ignore_patterns("weights.pt", "checkpoints"))
    Image.fromarray(rgb(16, 16)).save(tmp_path / "x.png")
    done = cli("ulrzoo predict", f"ckpt={copy}", f"input={tmp_path / 'x.png'}", f"out={tmp_path / 'p'}",
               "device=cpu")
    assert done.returncode == 1                   # before: exit 0, predicted with the original's weights
    assert str(copy / "weights.pt") in done.stderr and str(trained / "weights.pt") in done.stderr
    assert "Traceback" not in done.stderr and not list((tmp_path / "p").glob("*.png"))
    with pytest.raises(FileNotFoundError, match="copy of it"):
        load_checkpoint(copy)


def test_stage_run_folder_finds_its_cached_weights_and_says_when_they_are_gone(tiny_cfg, tmp_path, monkeypatch):
    """A stage run (PP-384's hr_seg) keeps its weights in the stage cache; written with relative paths, from
    the project folder, as with the default paths.output_dir=outputs, paths.cache_dir=.cache/ulrzoo."""
    _, over = tiny_cfg("hr_seg", "deeplab", tmp_path)
    over = [o for o in over if not o.startswith(("paths.output_dir", "paths.cache_dir", "disc."))]
    over += ["paths.output_dir=outputs", "paths.cache_dir=.cache/ulrzoo"]
    project = tmp_path / "project"
    project.mkdir()
    monkeypatch.chdir(project)
    stage_as_run(compose(over), "outputs/runs/pp", over)
    run_dir = project / "outputs" / "runs" / "pp"
    recorded = json.loads((run_dir / "results.json").read_text())["checkpoints"]["weights"]
    assert not (run_dir / "weights.pt").exists() and not pathlib.Path(recorded).is_absolute()
    cached = project / recorded

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)                  # before: the relative cache path was looked up here
    assert load_checkpoint(run_dir).path.resolve() == cached.resolve()
    copy = tmp_path / "copied-pp"
    shutil.copytree(run_dir, copy)
    monkeypatch.chdir(project)                    # the cache path exists from here: the copy keeps working
    assert load_checkpoint(copy).path.resolve() == cached.resolve()

    shutil.move(project / ".cache", tmp_path / "moved-cache")
    Image.fromarray(rgb(16, 16)).save(tmp_path / "x.png")
    done = cli("ulrzoo predict", f"ckpt={copy}", f"input={tmp_path / 'x.png'}", f"out={tmp_path / 'p'}",
               "device=cpu", cwd=project)
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert str(copy) in done.stderr and recorded in done.stderr and "stage cache" in done.stderr


# ---------------------------------------------------------------- 10: no unsafe advice, a hint that fits
def test_load_errors_drop_torchs_unsafe_advice_and_fit_the_caller(trained, tmp_path):
    pickled = tmp_path / "pickled.pt"
    torch.save({"sr": {}, "where": pathlib.Path("/tmp")}, pickled)   # code a weights-only load refuses to run
    with pytest.raises(Exception) as raw:
        torch.load(pickled, weights_only=True)
    assert "weights_only" in str(raw.value)       # the reference: what torch itself advises
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    Image.fromarray(rgb(16, 16)).save(tmp_path / "x.png")
    for bad in (pickled, garbage):
        for done in (cli("ulrzoo predict", f"ckpt={bad}", f"input={tmp_path / 'x.png'}", f"out={tmp_path / 'p'}"),
                     cli("ulrzoo eval", f"ckpt={bad}", "data=synthetic", f"out={tmp_path / 'e'}")):
            assert done.returncode == 1 and str(bad) in done.stderr and "Traceback" not in done.stderr
            assert "weights_only" not in done.stderr and "retrain" not in done.stderr, done.stderr
            assert "not a usable model file" in done.stderr and "ckpt=" in done.stderr
    # training keeps its own remedy for the checkpoints it resumes from
    with pytest.raises(CorruptFileError) as err:
        AtomicCheckpointIO().load_checkpoint(pickled)
    assert "retrain=true" in str(err.value) and "weights_only" not in str(err.value)
    assert "pathlib.PosixPath" in str(err.value)


# ---------------------------------------------------------------- 11: predict's output folder
def test_predict_into_its_input_folder_never_predicts_its_own_outputs(trained, tmp_path):
    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in range(2):
        Image.fromarray(rgb(40, 48, i)).save(folder / f"im{i}.png")
    args = (f"ckpt={trained}", f"input={folder}", f"out={folder}", "device=cpu", "save_lr=true")
    first = cli("ulrzoo predict", *args)
    assert first.returncode == 0, first.stderr
    after_first = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert sorted(after_first) == sorted(f"im{i}{t}.png" for i in range(2) for t in ("", "_pred", "_vis", "_lr"))
    second = cli("ulrzoo predict", *args)         # before: im0_pred_pred.png, im0_vis_pred.png, ...
    assert second.returncode == 0, second.stderr
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == after_first
    assert "skipping 6 file(s) named like predict's own outputs" in second.stderr
    assert sorted(line.split(":")[0] for line in second.stdout.splitlines()) == ["im0", "im1"]


@pytest.mark.parametrize("where", ["the folder", "its parent"])
def test_predict_into_a_read_only_folder_is_one_line_naming_it(trained, tmp_path, where):
    Image.fromarray(rgb(40, 48)).save(tmp_path / "x.png")
    locked = tmp_path / "locked"
    locked.mkdir()
    out = locked if where == "the folder" else locked / "new"
    locked.chmod(0o555)
    try:
        done = cli("ulrzoo predict", f"ckpt={trained}", f"input={tmp_path / 'x.png'}", f"out={out}", "device=cpu",
                   as_user=True)
    finally:
        locked.chmod(0o755)
    assert done.returncode == 1 and "Traceback" not in done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith("error")]
    assert len(errors) == 1 and str(out) in errors[0] and "out=" in errors[0], done.stderr


# ---------------------------------------------------------------- 12: label/image size messages
def test_label_size_mismatch_names_label_and_image_with_full_paths(trained, tmp_path):
    images, labels = labelled_folder(tmp_path, n=1, label_size=(32, 36))
    expected = f"label {labels / 'f0.png'} is 32x36 but image {images / 'f0.png'} is 32x32"
    with pytest.raises(FolderDataError) as err:
        FolderScenes(images, labels, 32, load_checkpoint(trained).degradation)
    assert expected in str(err.value)
    done = cli("ulrzoo eval", f"ckpt={trained}", "data=folder", f"data.images={images}", f"data.labels={labels}",
               f"out={tmp_path / 'e'}", "device=cpu")
    assert done.returncode == 1 and expected in done.stderr, done.stderr


# ---------------------------------------------------------------- 15: prepare checks out= first
def test_prepare_refuses_an_existing_out_before_checksumming_the_source(tmp_path):
    src, out, mine = tmp_path / "src", tmp_path / "cache", tmp_path / "mine"
    write_dformer(src)
    prepare("sunrgbd", src, out, size=CROP)
    created = read_manifest(out)["created"]
    done = cli("ulrzoo prepare", "sunrgbd", f"src={src}", f"out={out}", f"size={CROP}")
    assert done.returncode == 2 and "force=true" in done.stderr and str(out) in done.stderr
    assert "checksumming" not in done.stdout and done.stdout == ""   # before: it opened and checksummed first
    assert read_manifest(out)["created"] == created
    mine.mkdir()
    (mine / "precious.txt").write_text("keep")
    said: list[str] = []
    with pytest.raises(Exception, match="not a prepared cache"):
        prepare("sunrgbd", src, mine, size=CROP, force=True, progress=said.append)
    assert said == [] and (mine / "precious.txt").read_text() == "keep"
