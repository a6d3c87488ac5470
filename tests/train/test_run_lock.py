"""Issue #14 item 6: two identical commands started together train once; the second waits for the run lock,
then reuses the first one's results, and results.json says what really happened (the stage was trained).

`pp` is a run that tests into its own folder (its HR stage trains in the cache); `hr_seg` is a stage asked
for by name (the run folder shows the stage trained in the cache): the issue's "reused" record came from it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.parametrize("pipeline", ["pp", "hr_seg"])
def test_two_identical_runs_train_once_and_the_second_reuses(tmp_path, tiny, pipeline):
    args = [f"+pipeline={pipeline}", "+seg=deeplab"] + [o for o in tiny(tmp_path) if not o.startswith("disc.")]
    args += ["scale.epochs.hr_seg=3"]   # a few seconds of training: the second command arrives while it runs
    env = {**os.environ, "WANDB_MODE": "disabled"}
    logs = [tmp_path / f"log{i}.txt" for i in (1, 2)]
    procs = [subprocess.Popen([sys.executable, "-m", "ulrzoo", *args], env=env, stdout=open(log, "w"),
                              stderr=subprocess.STDOUT) for log in logs]
    for proc in procs:
        proc.wait(timeout=600)
    outs = [log.read_text() for log in logs]
    assert [p.returncode for p in procs] == [0, 0], "\n\n".join(o[-3000:] for o in outs)

    reused = [o for o in outs if "finished earlier: nothing retrained" in o]
    made = [o for o in outs if o not in reused]
    assert len(reused) == 1 and len(made) == 1, "\n\n".join(o[-3000:] for o in outs)
    assert "waiting for it to finish" in reused[0] and "reusing the results it wrote" in reused[0]
    assert sum(o.count("training it now") for o in outs) == 1          # the stage trained once, by one of them

    paths = {o.strip().splitlines()[-1] for o in outs}
    assert len(paths) == 1                                              # both name the one results.json
    results_path = Path(paths.pop().removeprefix("results: "))
    assert len(list((tmp_path / "out").glob("**/results.json"))) == 1
    results = json.loads(results_path.read_text())
    stages = [results["stage"]] if pipeline == "hr_seg" else list(results["stages"].values())
    assert [s["status"] for s in stages] == ["trained"]                 # what that pair of commands did
    assert "reused" not in results
    # the reusing command printed the file's own numbers
    assert f"{results['test']['mIoU']:.4f}" in reused[0]
