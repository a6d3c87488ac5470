"""Every command that README.md and docs/*.md give a user, run at tiny settings (issue 26: a documented command
must not break silently; `bench deploy=true` broke because a default changed and no test ran it).

One case per command (id = file:line, [ALT] for each alternative of `a|b|c`). A command is run unless the SKIP
table below names it with the reason; a command that is neither runnable here nor skipped fails, and so does a
SKIP row that no longer matches any command. Commands run as a user following the docs would: in one working
folder (a tmp dir) with ULRZOO_OUTPUT / ULRZOO_CACHE / ULRZOO_WEIGHTS pointing into it, so that the documented
relative paths (`outputs/runs/...`, `outputs/privacy/attack-lr16-quick`) are where the commands put things.
Placeholders (RUN, DIR, IMG, <date>, /data/...) become what an earlier command made: a run folder is trained
once (memoised by its command line) and shared. Tiny settings are appended to each command (TRAIN_TINY,
NAV_TINY, ...): later key=value arguments win.

`ulrzoo SUB ...` commands other than training run in this process through `ulrzoo.cli.main` (the console
script's own function: a subprocess per command would cost a torch + Lightning import each); training, the
zoo's runs and every `python -m ulrzoo ...` run in a subprocess, as written.

    pytest -n 0 -p no:cacheprovider -m slow tests/cli/test_documented_commands.py
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import subprocess
import sys
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest

from helpers.doc_commands import TIME_TABLE, DocCommand, documented_commands
from helpers.paths import REPO

pytestmark = pytest.mark.slow


DOCS = documented_commands(REPO)

# Regex (searched in the command as written) -> why it is not run here. Keep each row as narrow as it can be.
SKIP: dict[str, str] = {
    r"^pip ": "installs into the environment under test (and needs the package index)",
    r"^(ruff|pytest)\b": "the developer checks: the lint and the test suite itself (.ci/run runs them)",
    r"^vllm serve": "a VLM server: a GPU and a model download",
    r"evaluator=vlm": "needs a running VLM server (tests/privacy/test_vlm.py uses a loopback one)",
    r"trainer=gpu|hydra/launcher=ulrzoo_slurm": "needs a GPU (or a SLURM cluster)",
    r"data=sunrgbd|data=nyuv2": "trains or scores on the real SUN RGB-D / NYUv2 (their prepare commands run here, "
                                "on fake sources)",
    r"^(?!ulrzoo weights ).*scale=paper": "the paper scale: pretrained weights and hours of CPU (its quick form is run)",
    r"^ulrzoo train \+pipeline=P \+seg=S": "a synopsis in the flow diagram (P, S, [overrides]); its concrete "
                                           "forms are the training commands run here",
    r"\+sweep=T$": "a synopsis (T: a sweep name); every sweep file's documented command is run",
    r"\+seg=unet": "the extension example: conf/seg/unet.yaml is the reader's own file",
    r"evaluator=ocr,blur": "the extension example: the blur evaluator is the reader's own module",
    r"engine\._target_=mypkg\.": "the extension example: mypkg.raycast is the reader's own module "
                                 "(tests/nav/test_toy_engine.py runs an engine like it)",
    r"^ulrzoo weights download": "downloads pretrained files: needs the network",
    r"^ulrzoo nav evaluate '?ckpt=\$R/": "NAV.md's Table 9 measurements: the four simworld models of the nav recipe "
                                        "(40 CPU minutes of training, 50 of evaluation); README's `ulrzoo nav "
                                        "evaluate` line runs the command",
    r"^ulrzoo report outputs/nav/table9-5h$": "the report of those measurements (README's `ulrzoo report outputs/nav/eval` "
                                           "runs the same report on a tiny evaluation)",
    r"^(\w+=\S+ )*ulrzoo bench scales=quick( segs=deeplab)?$": "the overhead table: 4 rounds of Lightning-vs-bare FJL "
        "training at batch 8 per backbone, ~4 CPU minutes for DeepLab alone even at steps=1; `ulrzoo bench "
        "where=true scales=quick` runs the same models here",
    r"^ulrzoo bench$": "FJL training steps at the paper scale with SAM and DeepLab on the CPU: minutes, over this "
                       "file's budget (its quick form, `ulrzoo bench scales=quick`, is run)",
    r"^ulrzoo bench sam_ratios=true": "builds SAM ViT-H (685 M parameters, ~3 GB) and runs ViT-B at 1024 on the "
                                      "CPU: minutes, over this file's budget",
    r"^ulrzoo bench deploy=true scales=paper .*medium-seed0": "paper-scale deploy bench of two medium-scale runs "
                                                             "(hours of training); README's quick form is run",
}

# Commands whose documented answer is a non-zero status: regex -> (status, text the output must hold).
EXPECT: dict[str, tuple[int, str]] = {
    # README: "exit 1 while a required file is missing"; ULRZOO_WEIGHTS is an empty folder here
    r"^ulrzoo weights \+pipeline=ours \+seg=deeplab scale=paper$": (1, "missing"),
}

# Appended to every training (a run, `zoo run`, each job of a sweep): one step of each stage, two images a split.
# The quick scale's sizes stay (lr_size=32 needs scale.hr > 32; int8 export is to be checked at sr_in=16).
TRAIN_TINY = ["scale.epochs.hr_seg=1", "scale.epochs.sr_pretrain=1", "scale.epochs.joint=1",
              "scale.limit_train_batches=1", "scale.limit_val_batches=1", "scale.batch_size=2",
              "data.splits.train=2", "data.splits.val=2", "data.splits.test=2", "trainer.num_sanity_val_steps=0",
              "logger.wandb.enabled=false", "trainer.enable_progress_bar=false", "weights.search_caches=false"]
NAV_TINY = ["algorithm.max_steps=4", "world.rooms=[1,1]", "world.extra_furniture=[1,2]", "render.oracle_size=48"]
PROTOCOL_TINY = ["protocol.repeats=1", "protocol.targets=[chair]", "protocol.starts=[corridor]"]
ATTACK_TINY = ["steps=2", "num=4", "batch=2"]
PRIVACY_TINY = ["data.num=2"]   # the built-in set only
# python -c programs: text -> its tiny form (PERFORMANCE.md's FLOP table, at the quick scale alone: the paper
# scale's RRDB at 96 -> 384 costs a CPU minute to build and count)
PROGRAM_TINY = {"for scale in ('paper', 'medium', 'quick'):": "for scale in ('quick',):"}
SWEEP_ENTRY = {"privacy": "ours", "nav": "ours"}   # a sweep's jobs, cut to one entry (default: pp-deep, no stages)
SEED_GRID = {"seed=0,1,2": "seed=0,1"}   # a grid still, of two jobs (tests/train/test_sweeps.py counts a grid's jobs)

# Placeholders of run folders -> (zoo entry, extra overrides) whose tiny run stands in.
RUNS = {"RUN": ("ours", ()), "RUN_A": ("ours", ()), "RUN_B": ("ours-wo-sad", ()), "RUN_OURS": ("ours", ()),
        "RUN_OURS8": ("ours-8", ()), "RUN_OURS32": ("ours-32", ()), "CKPT": ("ours", ()), "PATH": ("ours", ())}


# Runs that placeholders stand for, started in the background first (each exactly as _run_folder runs it); the
# documented trainings and sweeps follow them in reading order.
PREFETCH = [["ulrzoo", "zoo", "run", "ours", *TRAIN_TINY],                                    # RUN
            ["ulrzoo", "+pipeline=ours", "+seg=dformer", "data.depth=true", *TRAIN_TINY]]      # README's RGB-D run


# ------------------------------------------------------------------------------------------------- the cases
@dataclass(frozen=True)
class Case:
    cmd: DocCommand
    words: tuple[str, ...]   # one alternative of each `a|b` value
    id: str


def _cases() -> list[Case]:
    cases, seen = [], {}
    for cmd in DOCS:
        n = seen[cmd.id] = seen.get(cmd.id, 0) + 1
        base = cmd.id if n == 1 else f"{cmd.id}#{n}"
        alt = next((i for i, w in enumerate(cmd.words) if re.fullmatch(r"[\w.]+=[\w./]+(\|[\w./]+)+", w)), None)
        if alt is None:
            cases.append(Case(cmd, cmd.words, base))
            continue
        key, values = cmd.words[alt].split("=", 1)
        for value in values.split("|"):
            words = (*cmd.words[:alt], f"{key}={value}", *cmd.words[alt + 1:])
            cases.append(Case(cmd, words, f"{base}[{value}]"))
    return cases


CASES = _cases()


def skip_reason(text: str) -> str | None:
    return next((why for pattern, why in SKIP.items() if re.search(pattern, text)), None)


class NoPlan(Exception):
    """A documented command this file does not know how to run at tiny settings."""


# ------------------------------------------------------------------------------------------------- the session
@dataclass
class Result:
    argv: list[str]
    status: int
    output: str
    seconds: float

    def tail(self, n: int = 4000) -> str:
        return self.output[-n:]


class Session:
    """One working folder shared by every command, and the memoised runs of each distinct command line."""

    def __init__(self, root: Path):
        self.root = root
        self.env = {"ULRZOO_OUTPUT": str(root / "outputs"), "ULRZOO_CACHE": str(root / "cache"),
                    "ULRZOO_WEIGHTS": str(root / "weights"), "WANDB_MODE": "disabled", "WANDB_SILENT": "true",
                    "HYDRA_FULL_ERROR": "0"}
        self.done: dict[tuple, Result] = {}
        self.started: dict[tuple, Future] = {}
        self.pool = ThreadPoolExecutor(max_workers=2)   # subprocesses, two at a time: the machine's two cores

    # ---- running
    def run(self, argv: list[str], env: dict | None = None) -> Result:
        """`argv` (a command line starting ulrzoo or python), once per session: in this process for a ulrzoo
        subcommand that does not train, else in a subprocess."""
        key = _key(argv, env)
        if key not in self.done:
            if _in_process(argv) and not env:
                start = time.monotonic()
                status, output = self._main(argv[1:])
                self.done[key] = Result(argv, status, output, time.monotonic() - start)
            else:
                self.done[key] = self.start(argv, env).result()
        return self.done[key]

    def start(self, argv: list[str], env: dict | None = None) -> Future:
        """Start the subprocess of `argv` in the background (once); run() of the same line waits for it."""
        key = _key(argv, env)
        if key not in self.started:
            self.started[key] = self.pool.submit(self._timed, argv, env or {})
        return self.started[key]

    def _timed(self, argv: list[str], env: dict) -> Result:
        start = time.monotonic()
        status, output = self._subprocess(argv, env)
        return Result(argv, status, output, time.monotonic() - start)

    def _main(self, args: list[str]) -> tuple[int, str]:
        import torch

        from ulrzoo.cli import main

        out, threads = io.StringIO(), torch.get_num_threads()
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
                status = main(args)
        except SystemExit as exit_:   # a command that exits by itself (Hydra's help)
            status = exit_.code if isinstance(exit_.code, int) else (0 if exit_.code is None else 1)
        except Exception as err:   # noqa: BLE001  (a traceback is the command's failure, reported with the rest)
            import traceback

            out.write(traceback.format_exc())
            status = f"raised {type(err).__name__}"
        finally:
            torch.set_num_threads(threads)   # threads=1 of one command must not slow the next
        return status, out.getvalue()

    def _subprocess(self, argv: list[str], env: dict) -> tuple[int, str]:
        exe = {"ulrzoo": [str(Path(sys.executable).parent / "ulrzoo")], "python": [sys.executable]}[argv[0]]
        if not Path(exe[0]).exists():   # no console script beside this interpreter
            exe = [sys.executable, "-m", "ulrzoo"]
        proc = subprocess.run([*exe, *argv[1:]], cwd=self.root, env={**os.environ, **self.env, **env},
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=900)
        return proc.returncode, proc.stdout

    def must(self, argv: list[str]) -> Result:
        """Run a command another one needs; a failure here is named as the prerequisite's."""
        r = self.run(argv)
        if r.status != 0:
            pytest.fail(f"prerequisite failed (exit {r.status}): {shlex.join(argv)}\n{r.tail()}", pytrace=False)
        return r

    # ---- what placeholders stand for
    def zoo_run(self, entry: str, extra=()) -> Path:
        """The run folder of `ulrzoo zoo run ENTRY [extra]` at tiny settings (README's own command)."""
        return _results_dir(self.must(["ulrzoo", "zoo", "run", entry, *extra, *TRAIN_TINY]))

    def train(self, overrides) -> Path:
        return _results_dir(self.must(["ulrzoo", *overrides, *TRAIN_TINY]))

    def images(self) -> Path:
        """inputs/: two RGB images (DIR), one alone (IMG), a 3-frame video (VIDEO), 16-bit depth (DEPTH_DIR)."""
        import cv2
        import numpy as np

        base = self.root / "inputs"
        if not base.is_dir():
            rng = np.random.default_rng(0)
            for sub in ("dir", "depth", "img", "mine/rgb", "mine/labels"):
                (base / sub).mkdir(parents=True)
            for i in range(2):
                rgb = rng.integers(0, 256, (72, 80, 3), dtype=np.uint8)   # >= the 64 crop of data=folder
                cv2.imwrite(str(base / "dir" / f"f{i}.png"), rgb)
                cv2.imwrite(str(base / "mine/rgb" / f"f{i}.png"), rgb)
                cv2.imwrite(str(base / "mine/labels" / f"f{i}.png"), rng.integers(0, 41, (72, 80), dtype=np.uint8))
                cv2.imwrite(str(base / "depth" / f"f{i}.png"), rng.integers(500, 8000, (72, 80)).astype(np.uint16))
            cv2.imwrite(str(base / "img" / "photo.png"), rgb)
            video = cv2.VideoWriter(str(base / "clip.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 5, (64, 48))
            for _ in range(3):
                video.write(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8))
            video.release()
        return base

    def privacy_folder(self) -> Path:
        """A privacy_folder set: DIR/<category>/<image>.png, two categories, one image each."""
        import cv2
        import numpy as np

        base = self.root / "privacy_set"
        if not base.is_dir():
            rng = np.random.default_rng(1)
            for cat in ("face", "debit_card"):
                (base / cat).mkdir(parents=True)
                cv2.imwrite(str(base / cat / "001.png"), rng.integers(0, 256, (96, 80, 3), dtype=np.uint8))
        return base

    def loader_cache(self) -> Path:
        root = self.root / "fake64"
        self.must(["ulrzoo", "bench", "loader", f"root={root}", "make_fake=8", "fake_size=64", "batches=1",
                   "workers=0", "batch=2"])
        return root

    def sunrgbd_source(self) -> Path:
        from helpers.sunrgbd_sources import write_official

        src = self.root / "data" / "SUNRGBD-release"
        if not src.is_dir():
            write_official(src)
        return src

    def nyuv2_sources(self) -> None:
        """nyu_depth_v2_labeled.mat (v7.3, as h5py sees MATLAB's HxWxN arrays), labels40.mat, splits.mat in the
        working folder, where README's relative names point."""
        import h5py
        import numpy as np
        import scipy.io

        if (self.root / "splits.mat").is_file():
            return
        rng = np.random.default_rng(2)
        n, h, w = 8, 36, 44
        with h5py.File(self.root / "nyu_depth_v2_labeled.mat", "w") as f:
            f["images"] = rng.integers(0, 256, (n, 3, w, h), dtype=np.uint8)
            f["labels"] = rng.integers(0, 895, (n, w, h)).astype(np.uint16)
            f["depths"] = rng.uniform(0.5, 9.5, (n, w, h)).astype(np.float32)
        scipy.io.savemat(self.root / "labels40.mat",
                         {"labels40": rng.integers(0, 41, (h, w, n)).astype(np.uint8)})
        scipy.io.savemat(self.root / "splits.mat", {"trainNdxs": np.arange(1, 6, dtype=np.float64)[:, None],
                                                    "testNdxs": np.arange(6, 9, dtype=np.float64)[:, None]})

    def ulr2ss_source(self) -> Path:
        from helpers.ulr2ss import FIXTURE, stand_in_weights

        if not (FIXTURE / "layout.tsv").is_file():
            pytest.skip(f"the authors' checkpoint: its stand-in needs the fixture at {FIXTURE}")
        import torch

        src = self.root / "joint_checkpoint_best.pth"
        if not src.is_file():
            gen, seg = stand_in_weights(0)
            torch.save({"gen_state_dict": gen, "seg_state_dict": seg}, src)
        return src

    def privacy_of_run(self) -> Path:
        """A privacy evaluation folder holding RUN's rows (`zoo card RUN privacy=DIR`)."""
        out = self.root / "outputs" / "privacy" / "run"
        self.must(["ulrzoo", "privacy", "evaluator=ocr,face", f"ckpt={self.zoo_run('ours')}", f"out={out}",
                   *PRIVACY_TINY])
        return out

    def sweep_dir(self, name: str) -> Path:
        """The folder of the tiny `python -m ulrzoo -m +sweep=NAME` (its documented command, memoised)."""
        self.must(sweep_argv(["python", "-m", "ulrzoo", "-m", f"+sweep={name}"]))
        dirs = sorted((self.root / "outputs" / "sweeps" / name).glob("*/"))
        assert dirs, f"the {name} sweep wrote no folder under outputs/sweeps/{name}"
        return dirs[-1]


def _key(argv: list[str], env: dict | None) -> tuple:
    """A command's memo key: the same arguments in another order are the same command (README's `bench deploy=true
    ckpt=RUN threads=1 out=DIR` and its synopsis `bench deploy=true [ckpt=RUN]... [threads=N] [out=DIR]`)."""
    head = 3 if argv[:3] == ["python", "-m", "ulrzoo"] else 2
    return tuple(argv[:head]), tuple(sorted(argv[head:])), tuple(sorted((env or {}).items()))


def _trains(words) -> bool:
    """A training or a sweep (no placeholders to resolve: its plan starts nothing)."""
    words = [w for w in words if not re.fullmatch(r"[A-Z_][A-Z0-9_]*=\S*", w)]
    if "--help" in words:
        return False
    if words[:3] == ["python", "-m", "ulrzoo"]:
        return True
    return words[0] == "ulrzoo" and len(words) > 1 and (words[1][0] in "+-" or "=" in words[1] or
                                                        words[1] == "train" or words[1:3] == ["zoo", "run"])


def _in_process(argv: list[str]) -> bool:
    """A ulrzoo subcommand that does not train (zoo: only list, show and card; run starts a training)."""
    if argv[0] != "ulrzoo" or len(argv) < 2:
        return False
    if argv[1] == "zoo":
        return argv[2:3] != ["run"]
    return argv[1] == "--help" or (argv[1] != "train" and "=" not in argv[1] and not argv[1].startswith("-"))


def _results_dir(r: Result) -> Path:
    found = re.findall(r"^results: (.+)$", r.output, flags=re.M)
    assert found, f"no 'results: <path>' line from {shlex.join(r.argv)}\n{r.tail()}"
    path = Path(found[-1].strip())
    return path.parent if path.name == "results.json" else path


# ------------------------------------------------------------------------------------------------- the plans
def sweep_argv(words: list[str]) -> list[str]:
    """A documented sweep, cut to one entry unless it names its own, with tiny jobs and tiny steps after them."""
    name = next((w.split("=", 1)[1] for w in words if w.startswith("+sweep=")), None)
    extra = list(TRAIN_TINY)
    if not any(w.startswith("hydra.sweeper.entries=") for w in words):
        extra.append(f"hydra.sweeper.entries=[{SWEEP_ENTRY.get(name, 'pp-deep')}]")
    if name == "privacy":
        extra += ["hydra.sweeper.privacy.attack_lr_sizes=[16]", f"hydra.sweeper.privacy.attack_args={_list(ATTACK_TINY)}",
                  f"hydra.sweeper.privacy.eval_args={_list(PRIVACY_TINY)}"]
    if name == "nav":
        extra.append(f"hydra.sweeper.nav.eval_args={_list(NAV_TINY + PROTOCOL_TINY)}")
    return [*words, *extra]


def _list(overrides: list[str]) -> str:
    """A Hydra list of override strings (quoted: `=` and `[` are not plain list values)."""
    return "[" + ",".join(f"'{o}'" for o in overrides) + "]"


def _brackets(words: list[str]) -> list[str]:
    """Optional parts of a synopsis: `[k=v]` and `[k=v]...` are given once; `[key=value ...]`, `[overrides]`
    (more settings: the tiny ones fill them) are dropped."""
    out, skipping = [], False
    for w in words:
        if skipping:
            skipping = not w.endswith("]")
        elif re.fullmatch(r"\[[^\[\]\s]+=[^\[\]\s]*\](\.\.\.)?", w):
            out.append(w[1:w.index("]")])
        elif w in ("[overrides]",):
            continue
        elif w.startswith("["):
            skipping = not w.endswith("]")
        else:
            out.append(w)
    return out


def _run_folder(s: Session, value: str) -> str:
    """A run folder named in the docs -> the tiny run that stands in for it."""
    if value in RUNS:
        entry, extra = RUNS[value]
        return str(s.zoo_run(entry, extra))
    if value == "weights/ulr2ss.pt":   # the authors' model, converted (README): the tiny run has its interface
        return str(s.zoo_run("ours"))
    m = re.fullmatch(r"outputs/runs/(\w+)-(\w+)/(quick|paper|medium|nav)-seed0(?:/(.+))?", value)
    if m:
        pipeline, seg, _, extra = m.groups()
        extra = extra.split(",") if extra else []
        if (pipeline, seg) == ("ours", "deeplab"):
            return str(s.zoo_run("ours", extra))
        return str(s.train([f"+pipeline={pipeline}", f"+seg={seg}", *extra]))
    raise NoPlan(f"no run stands in for {value!r}: add it to RUNS or _run_folder")


def _report_input(s: Session, value: str) -> str:
    """A folder `ulrzoo report` reads -> made by the command that writes it."""
    if value in ("outputs/sweeps", "outputs/sweeps/table3"):
        s.sweep_dir("table3")
    elif (m := re.fullmatch(r"outputs/sweeps/(\w+)/<date>", value)):
        return str(s.sweep_dir(m.group(1)))
    elif value == "outputs/eval":
        s.must(["ulrzoo", "eval", f"ckpt={s.zoo_run('ours')}", *_folder_data(s)])
    elif value == "outputs/nav/eval":
        s.must(["ulrzoo", "nav", "evaluate", f"ckpt={s.zoo_run('ours', ['data=simworld'])}", "ckpt=oracle",
                *NAV_TINY, *PROTOCOL_TINY])
    elif value == "outputs/bench/deploy":   # PERFORMANCE.md's paper-scale bench: README's quick one writes it
        args = ["bench", "deploy=true", f"ckpt={s.zoo_run('ours')}", "threads=1", "out=outputs/bench/deploy"]
        s.must(["ulrzoo", *args, *_tiny("bench", ["ulrzoo"], args)])   # README's line, as plan() runs it
    elif value in ("outputs/runs", "DIRS"):
        return str(s.zoo_run("ours")) if value == "DIRS" else value
    else:
        raise NoPlan(f"nothing here writes the report input {value!r}: add it to _report_input")
    return value


def _folder_data(s: Session) -> list[str]:
    base = s.images()
    return ["data=folder", f"data.images={base / 'mine/rgb'}", f"data.labels={base / 'mine/labels'}",
            "data.label_map=nyu40"]


def plan(case: Case, s: Session) -> tuple[list[str], dict]:
    """The command line (and extra environment) that runs `case` at tiny settings in the session's folder."""
    words, env = list(case.words), {}
    while words and re.fullmatch(r"[A-Z_][A-Z0-9_]*=\S*", words[0]):
        var, value = words.pop(0).split("=", 1)
        env[var] = "1" if value == "N" else value
    words = _brackets(words)
    if words[0] == "python" and words[1] == "-c":
        program = words[2]
        for long, short in PROGRAM_TINY.items():
            program = program.replace(long, short)
        return [*words[:2], program, *words[3:]], env
    if words[0] == "python":
        if words[1:3] != ["-m", "ulrzoo"]:
            raise NoPlan("a python command other than `python -m ulrzoo` / `python -c`")
        head, args = ["python", "-m", "ulrzoo"], words[3:]
    elif words[0] == "ulrzoo":
        head, args = ["ulrzoo"], words[1:]
    else:
        raise NoPlan(f"a {words[0]} command")
    sub = args[0] if args and args[0] in ("predict", "eval", "export", "bench", "report", "zoo", "weights",
                                          "prepare", "convert", "privacy", "attack", "nav", "train") else "train"
    if "--help" in args or "-h" in args or not args:
        return head + args, env
    out = []
    for i, w in enumerate(args):
        key, eq, value = w.partition("=")
        if sub == "report" and not eq and i > 0:
            w = _report_input(s, w)
        elif key in ("ckpt", "DIRS") and eq and value != "oracle":
            w = f"ckpt={_run_folder(s, value)}"
        elif key == "input" and value in ("IMG", "DIR", "VIDEO"):
            w = f"input={s.images() / {'IMG': 'img/photo.png', 'DIR': 'dir', 'VIDEO': 'clip.avi'}[value]}"
        elif key == "depth" and value == "DEPTH_DIR":
            w = f"depth={s.images() / 'depth'}"
        elif key == "data.images" and value in ("D", "/data/mine/rgb"):
            w = f"data.images={s.images() / 'mine/rgb'}"
        elif key == "data.labels" and value in ("L", "/data/mine/labels"):
            w = f"data.labels={s.images() / 'mine/labels'}"
        elif key == "data.root" and value == "DIR" and "data=privacy_folder" in args:
            w = f"data.root={s.privacy_folder()}"
        elif key == "root" and value == "ROOT":
            w = f"root={s.loader_cache()}"
        elif key == "src" and value == "/data/SUNRGBD-release":
            w = f"src={s.sunrgbd_source()}"
        elif value.startswith("/data/"):   # a user's absolute data path -> the working folder
            w = f"{key}={s.root}{value}"
        elif key == "attack" and value == "outputs/privacy/attack-lr16-quick":   # README's attack train writes it
            s.must(["ulrzoo", "attack", "train", "data=privacy_synthetic", "lr_size=16", *ATTACK_TINY])
        elif key == "out" and value == "DIR" and sub == "bench":   # where PERFORMANCE.md's report reads it
            w = "out=outputs/bench/deploy"
        elif key == "out" and re.fullmatch(r"[A-Z]+", value):   # a folder of the user's choosing
            w = f"out=out-{value.lower()}"
        elif args[:2] == ["zoo", "card"] and i == 2 and not eq:   # zoo card RUN
            w = _run_folder(s, w)
        elif args[:2] == ["zoo", "card"] and key == "privacy" and value == "DIR":
            w = f"privacy={s.privacy_of_run()}"
        elif value == "N" and key in ("lr_size", "threads"):
            w = f"{key}={16 if key == 'lr_size' else 1}"
        elif sub == "convert" and w == "joint_checkpoint_best.pth":
            w = str(s.ulr2ss_source())
        out.append(w)
    if "-m" in out:
        out = [SEED_GRID.get(w, w) for w in out]
    if sub == "prepare" and "nyuv2" in out:
        s.nyuv2_sources()
    argv = head + out
    left = [w for w in out if re.fullmatch(r"(\w[\w.]*=)?([A-Z][A-Z0-9_]*|.*<[^>]+>.*)", w)
            and not w.startswith("+")]
    if left:
        raise NoPlan(f"placeholders left: {left}")
    return argv + _tiny(sub, head, out), env


def _tiny(sub: str, head: list[str], args: list[str]) -> list[str]:
    if "-m" in args:   # a Hydra multirun: a sweep
        return sweep_argv(head + args)[len(head) + len(args):]
    if sub == "train" or args[:2] == ["zoo", "run"]:
        return TRAIN_TINY
    if sub == "predict":
        return []
    if sub == "eval":
        return ["data.splits.test=2"] if not any(a.startswith("data=") for a in args) else []
    if sub == "export":
        return ["parity_images=2", "calibration_images=2"]
    if sub == "bench":
        if "loader" in args:
            return ["batches=2"]
        if "deploy=true" in args:   # with ckpt=, that model alone: the random-weight ones run in the form without
            return ["scales=quick", "repeats=1", *(["archs="] if any(a.startswith("ckpt=") for a in args) else [])]
        if "where=true" in args:
            return ["steps=1"]
        if "backbones=true" in args:
            return []
        return ["steps=1", "paper_batch=1"]
    if sub == "privacy":
        return [] if "data=privacy_folder" in args else PRIVACY_TINY
    if sub == "attack":
        return ATTACK_TINY
    if sub == "nav":
        return NAV_TINY + (PROTOCOL_TINY if "evaluate" in args else [])
    if sub == "prepare":
        return ["size=32", "val_size=1"]
    return []


# ------------------------------------------------------------------------------------------------- the tests
@pytest.fixture(scope="module")
def session(tmp_path_factory):
    root = tmp_path_factory.mktemp("documented")
    s = Session(root)
    with pytest.MonkeyPatch.context() as mp:   # in-process commands: the same folder and environment
        mp.chdir(root)
        for key, value in s.env.items():
            mp.setenv(key, value)
        for argv in PREFETCH:   # the trainings start at once, two at a time in the background
            s.start(argv)
        for case in CASES:
            if skip_reason(case.cmd.text) is None and _trains(case.words):
                with contextlib.suppress(NoPlan):
                    s.start(*plan(case, s))
        yield s
        s.pool.shutdown(cancel_futures=True)



def test_the_docs_give_commands():
    # a parser that finds nothing would pass every other test here
    assert len(DOCS) > 60 and {c.file for c in DOCS} >= {"README.md", "docs/NAV.md", "docs/SWEEPS.md"}


def test_every_skip_row_matches_a_documented_command():
    stale = [p for p in SKIP if not any(re.search(p, c.text) for c in DOCS)]
    assert not stale, f"SKIP rows that match no documented command (remove them): {stale}"
    stale = [p for p in EXPECT if not any(re.search(p, c.text) for c in DOCS)]
    assert not stale, f"EXPECT rows that match no documented command (remove them): {stale}"


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_documented_command(case: Case, session: Session):
    reason = skip_reason(case.cmd.text)
    if reason:
        pytest.skip(reason)
    try:
        argv, env = plan(case, session)
    except NoPlan as why:
        pytest.fail(f"{case.id}: `{case.cmd.text}` is neither run nor in SKIP ({why}): teach plan() its tiny "
                    "form, or add a SKIP row with the reason", pytrace=False)
    r = session.run(argv, env)
    status, text = next((want for pattern, want in EXPECT.items() if re.search(pattern, case.cmd.text)), (0, ""))
    if r.status != status or text not in r.output:
        pytest.fail(f"{case.id}: `{case.cmd.text}` exited {r.status} (documented: {status})\nran: {shlex.join(argv)}"
                    f"\n{r.tail()}", pytrace=False)


def test_the_time_each_command_took(session: Session, record_property):
    """Not a timing test (it asserts no speed): the budget's figures, printed at the end of every run of this file
    by tests/conftest.py's terminal summary (two subprocesses run at once, so their times overlap)."""
    done = sorted(session.done.values(), key=lambda r: -r.seconds)
    assert done, "no documented command ran"
    lines = [f"{r.seconds:7.1f} s  exit {r.status}  {shlex.join(r.argv)[:140]}" for r in done]
    record_property(TIME_TABLE, f"{len(done)} commands, {sum(r.seconds for r in done):.0f} s summed\n"
                                + "\n".join(lines))
