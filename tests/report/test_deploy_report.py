"""The report's deployment table and speed figure from a hand-written ``bench deploy=true out=DIR`` results.json."""

from __future__ import annotations

import contextlib
import io
import json

from ulrzoo.cli.report import main
from ulrzoo.report.collect import collect

from helpers.markdown import cell


def bench_results(folder, rows):
    folder.mkdir(parents=True)
    block = {"cpu": "Test CPU (avx2)", "cores": 2, "torch": "2.x", "command": "ulrzoo bench deploy=true",
             "date": "2026-12-16 21:00 UTC", "rows": rows}
    (folder / "results.json").write_text(json.dumps({"deploy": block}))
    return folder


def row(model, backend, precision, ms, speedup, **extra):
    return {"model": model, "ckpt": None, "arch": "native", "scale": "medium", "backend": backend,
            "precision": precision, "threads": 1, "repeats": 20, "ms": ms, "fps": 1000 / ms, "gflop": 0.5,
            "speedup": speedup, **extra}


def test_deploy_table_and_speed_figure(tmp_path):
    trained = {"label_agreement": 0.998, "mIoU": 0.21, "mIoU_reference": 0.2105, "mIoU_change_points": -0.05}
    bench = bench_results(tmp_path / "bench", [row("ours-native", "eager", "fp32", 20.0, 1.0, **trained),
                                               row("ours-native", "onnx", "int8", 5.0, 4.0, **trained),
                                               row("ours (native, random weights)", "onnx", "fp32", 8.0, 2.5)])
    found = collect([bench])
    assert found.records == [] and len(found.deploy) == 1          # a bench is no run
    out = tmp_path / "rep"
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        assert main([str(bench), f"out={out}"]) == 0, err.getvalue()
    md = (out / "tables" / "deploy.md").read_text()
    assert cell(md, "ours-native [medium] onnx int8", "ms/frame") == "5.0"
    assert cell(md, "ours-native [medium] onnx int8", "vs eager fp32") == "4.00"
    assert cell(md, "ours-native [medium] onnx int8", "mIoU change (pt)") == "-0.05"
    assert cell(md, "ours (native, random weights) [medium] onnx fp32", "mIoU") == "—"
    assert "Test CPU (avx2)" in md and "ulrzoo bench deploy=true" in md
    png = out / "figures" / "speed.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 2000


def test_speed_figure_from_runs_alone(tmp_path):
    """Without a bench, the figure plots each run's own test-time s/image against its mIoU; with neither, it is
    skipped and says why."""
    from ulrzoo.report.figures import speed_figure

    run = tmp_path / "run"
    run.mkdir()
    (run / "results.json").write_text(json.dumps({
        "run": {"pipeline": "ours", "seg": "deeplab", "scale": "quick", "seed": 0, "data": "synthetic", "zoo": "ours",
                "is_stage": False, "overrides": ["+pipeline=ours", "+seg=deeplab"]},
        "test": {"mIoU": 0.16, "mAcc": 0.3}, "efficiency": {"seconds_per_image": 0.04, "device": "cpu"}}))
    made = speed_figure(collect([run]).records, [], tmp_path / "fig" / "speed")
    assert made.message == "speed figure: 1 runs, 0 bench rows" and made.paths[0].stat().st_size > 2000
    skipped = speed_figure([], [], tmp_path / "fig2" / "speed")
    assert skipped.paths == [] and "skipped" in skipped.message


def test_the_bench_writes_what_the_report_reads(tmp_path):
    from ulrzoo.cli.bench import write_deploy_results

    path = write_deploy_results(tmp_path / "bench", [row("ours", "onnx", "fp32", 10.0, 2.0)], "ulrzoo bench x")
    raw = json.loads(path.read_text())
    assert path.name == "results.json" and raw["deploy"]["command"] == "ulrzoo bench x"
    assert "cpu" in raw["deploy"] and raw["deploy"]["rows"][0]["ms"] == 10.0
    assert len(collect([tmp_path / "bench"]).deploy) == 1
