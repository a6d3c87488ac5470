"""`ulrzoo report`: tables, figures and the zoo README from run folders.

Two kinds of tests: one module fixture of three tiny REAL runs (pp-deep, fjl-deep at seeds 0 and 1) whose
report is checked against their results.json, numpy and zoo.yaml; and fast tests on hand-written results.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from ulrzoo.cli.report import main
from ulrzoo.report.collect import ReportInputError, Stat, collect
from ulrzoo.report.figures import NO_PRIVACY, pareto_front, privacy_figure, qualitative_figure
from ulrzoo.report.tables import SPECS, build_table, build_tables, check_paper_numbers
from ulrzoo.report.writers import latex_escape, to_csv, to_latex, to_markdown
from ulrzoo.zoo.registry import ZOO_FILE, load_zoo, paper_references

ZOO_YAML = yaml.safe_load(Path(ZOO_FILE).read_text())
PAPER = {e["name"]: e.get("paper") or {} for e in ZOO_YAML["entries"]}  # read independently of the registry
DASH = "—"


def run_report(*args) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


def csv_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def csv_cell(rows: list[dict], entry: str, metric: str, **match) -> dict:
    found = [r for r in rows if r["entry"] == entry and r["metric"] == metric
             and all(r[k] == v for k, v in match.items())]
    assert len(found) == 1, (entry, metric, found)
    return found[0]


def md_row(md: str, label: str) -> list[str]:
    lines = [line for line in md.splitlines() if line.startswith(f"| {label} |")]
    assert len(lines) == 1, (label, lines)
    return [c.strip() for c in lines[0].strip("|").split("|")]


def md_headers(md: str) -> list[str]:
    line = next(line for line in md.splitlines() if line.startswith("| method |"))
    return [c.strip() for c in line.strip("|").split("|")]


def md_value(md: str, label: str, header: str) -> str:
    return md_row(md, label)[md_headers(md).index(header)]


def check_tabular(tex: str) -> int:
    """The tabular's rows each have (columns - 1) '&' and end with '\\\\'; returns the number of rows."""
    spec = re.search(r"\\begin\{tabular\}\{([lrc]+)\}", tex)
    assert spec, tex
    columns = len(spec.group(1))
    body = tex[spec.end():tex.index(r"\end{tabular}")]
    rows = [line for line in body.splitlines() if line.strip() and not line.strip().startswith("\\")]
    assert tex.count(r"\toprule") == tex.count(r"\midrule") == tex.count(r"\bottomrule") == 1
    for line in rows:
        assert line.rstrip().endswith(r"\\"), line
        assert line.replace(r"\&", "").count("&") == columns - 1, line
    return len(rows)


# --- three tiny real runs ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def real(tmp_path_factory, tiny_cfg):
    from ulrzoo.train.run import execute

    root = tmp_path_factory.mktemp("report")
    sweep = root / "sweep"
    results = {}
    for pipeline, name, seed in (("pp", "pp-deep", 0), ("fjl", "fjl-deep", 0), ("fjl", "fjl-deep", 1)):
        cfg, over = tiny_cfg(pipeline, "deeplab", root, f"zoo={name}", f"seed={seed}")
        folder = sweep / name / f"seed{seed}"
        execute(cfg, folder, over)
        results[(name, seed)] = json.loads((folder / "results.json").read_text())
    (sweep / "crashed-run").mkdir()
    (sweep / "crashed-run" / "config.yaml").write_text("seed: 0\n")
    out, readme = root / "report", root / "README.md"
    rc, stdout, stderr = run_report(sweep, f"out={out}", f"zoo_readme={readme}")
    assert rc == 0, stderr
    return {"results": results, "out": out, "readme": readme, "stdout": stdout, "stderr": stderr, "sweep": sweep}


def _seeds(real, name, metric):
    key = "efficiency" if metric == "seconds_per_image" else "test"
    return [real["results"][(name, s)][key][metric] for s in (0, 1)]


def test_table3_numbers_are_the_runs_means_and_the_papers(real):
    rows = csv_rows(real["out"] / "tables" / "table3.csv")
    md = (real["out"] / "tables" / "table3.md").read_text()
    for metric, header in (("mIoU", "mIoU"), ("mAcc", "mAcc"), ("seconds_per_image", "s/img")):
        paper = PAPER["pp-deep"]["table3"][metric]
        one = real["results"][("pp-deep", 0)]
        ours = one["efficiency"][metric] if metric == "seconds_per_image" else one["test"][metric]
        cell = csv_cell(rows, "pp-deep", metric)
        assert float(cell["ours_mean"]) == ours and cell["ours_std"] == "" and cell["n"] == "1"
        assert float(cell["paper"]) == paper and float(cell["diff"]) == pytest.approx(ours - paper, abs=1e-12)
        assert md_value(md, "PP Deep", header) == f"{ours:.4f}"
        assert md_value(md, "PP Deep", f"{header} paper") == f"{paper:.4f}"
        assert md_value(md, "PP Deep", f"{header} Δ") == f"{ours - paper:+.4f}"

        values = _seeds(real, "fjl-deep", metric)
        mean, std = np.mean(values), np.std(values, ddof=1)
        paper = PAPER["fjl-deep"]["table3"][metric]
        cell = csv_cell(rows, "fjl-deep", metric)
        assert float(cell["ours_mean"]) == pytest.approx(mean, rel=1e-12)
        assert float(cell["ours_std"]) == pytest.approx(std, rel=1e-9) and cell["n"] == "2"
        assert float(cell["diff"]) == pytest.approx(mean - paper, abs=1e-12)
        assert md_value(md, "FJL Deep", header) == f"{mean:.4f} ± {std:.4f}"
        assert md_value(md, "FJL Deep", f"{header} Δ") == f"{mean - paper:+.4f}"
    assert md_row(md, "FJL Deep")[1] == "2"
    # entries not run: ours and diff are "—", the paper's value is there
    assert md_value(md, "Ours", "mIoU") == DASH and md_value(md, "Ours", "mIoU Δ") == DASH
    assert md_value(md, "Ours", "mIoU paper") == f"{PAPER['ours']['table3']['mIoU']:.4f}"
    assert csv_cell(rows, "ours", "mIoU")["ours_mean"] == "" and csv_cell(rows, "ours", "mIoU")["n"] == "0"
    assert "quick" in md and "synthetic" in md and "NOT comparable" in md


def test_table4_and_table5_metrics_and_missing_ones(real):
    rows = csv_rows(real["out"] / "tables" / "table4.csv")
    md = (real["out"] / "tables" / "table4.md").read_text()
    assert {r["table"] for r in rows} == {"table4"} and md.startswith("## Table 4: image and region metrics")
    for metric in ("psnr", "ssim", "ARI", "covering", "BF"):
        values = _seeds(real, "fjl-deep", metric)
        assert float(csv_cell(rows, "fjl-deep", metric)["ours_mean"]) == pytest.approx(np.mean(values), rel=1e-12)
        assert float(csv_cell(rows, "fjl-deep", metric)["paper"]) == PAPER["fjl-deep"]["table4"][metric]
    # LPIPS/FID are null without local weights: "—" in markdown, empty in CSV, and the reason in a note
    assert md_value(md, "FJL Deep", "LPIPS") == DASH and csv_cell(rows, "fjl-deep", "lpips")["ours_mean"] == ""
    assert "lpips_weights" in md and "fid_weights" in md
    assert md_value(md, "PP Deep", "PSNR") == f"{real['results'][('pp-deep', 0)]['test']['psnr']:.2f}"
    md5 = (real["out"] / "tables" / "table5.md").read_text()
    assert md5.startswith("## Table 5: MPICD")
    assert md_value(md5, "GT RGB", "MPICD paper") == f"{ZOO_YAML['references']['table5']['GT RGB']['MPICD']:.4f}"
    mpicd = _seeds(real, "fjl-deep", "MPICD")
    assert md_value(md5, "FJL Deep", "MPICD") == f"{np.mean(mpicd):.4f} ± {np.std(mpicd, ddof=1):.4f}"
    tex = (real["out"] / "tables" / "table5.tex").read_text()
    assert r"\label{tab:ulrzoo-table5}" in tex and r"\caption{Table 5: MPICD" in tex


def test_latex_tables_parse_as_tabulars(real):
    for name in SPECS:
        tex = (real["out"] / "tables" / f"{name}.tex").read_text()
        n_rows = check_tabular(tex)
        assert n_rows == len(csv_rows(real["out"] / "tables" / f"{name}.csv")) // len(SPECS[name].metrics) + 1
        assert r"\caption{" in tex


def test_figures_are_nonempty_png_and_pdf(real):
    for name in ("qualitative", "alpha", "resolution", "privacy"):
        png, pdf = (real["out"] / "figures" / f"{name}.{ext}" for ext in ("png", "pdf"))
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 2000, name
        assert pdf.read_bytes()[:5] == b"%PDF-" and pdf.stat().st_size > 1000, name
    from PIL import Image

    with Image.open(real["out"] / "figures" / "qualitative.png") as im:  # 6 columns (LR, 2 x (SR, pred), GT)
        assert im.width > im.height > 100
    report = (real["out"] / "report.md").read_text()
    assert NO_PRIVACY in report


def test_readme_report_index_and_printed_paths(real):
    readme = real["readme"].read_text()
    assert "ulrzoo report" in readme and "ulrzoo zoo run" in readme
    for (name, seed), res in real["results"].items():
        assert res["run"]["dir"] in readme and f"`{name}`" in readme
    fjl = next(line for line in readme.splitlines() if line.startswith("| `fjl-deep` |"))
    m = _seeds(real, "fjl-deep", "mIoU")
    assert f"{np.mean(m):.4f} ± {np.std(m, ddof=1):.4f}" in fjl and "| 2 |" in fjl and "seed0" in fjl and "seed1" in fjl
    assert f"{PAPER['fjl-deep']['table3']['mIoU']:.4f}" in fjl
    report = real["out"] / "report.md"
    for target in re.findall(r"\]\(([^)]+)\)", report.read_text()):
        assert (report.parent / target).is_file(), target
    printed = [Path(p) for p in real["stdout"].split()]
    assert report in printed and real["readme"] in printed and all(p.is_file() for p in printed)
    assert "without results.json" in real["stderr"] and "crashed-run" in real["stderr"]


# --- hand-written results ------------------------------------------------------------------------------


def fake_run(folder: Path, pipeline: str, seg: str, *, seed: int = 0, zoo: str | None = None,
             overrides: list[str] | None = None, scale: str = "quick", data: str = "synthetic", eval_data=None,
             config: dict | None = None, privacy=None, seconds: float | None = 0.01, **metrics) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    test = {"mIoU": 0.1, "mAcc": 0.2, "psnr": 20.0, "lpips": None,
            "image_metric_notes": {"lpips": "no lpips_weights given"}, **metrics}
    results = {"run": {"pipeline": pipeline, "seg": seg, "scale": scale, "seed": seed, "data": data, "zoo": zoo,
                       "is_stage": pipeline in ("hr_seg", "sr_pretrain"), "dir": str(folder),
                       "overrides": overrides or [f"+pipeline={pipeline}", f"+seg={seg}"]},
               "test": test}
    if seconds is not None:
        results["efficiency"] = {"seconds_per_image": seconds, "device": "cpu"}
    if eval_data:
        results["eval"] = {"ckpt": "x.ckpt", "data": eval_data, "data_root": "/data"}
    if privacy is not None:
        results["privacy"] = privacy
    (folder / "results.json").write_text(json.dumps(results))
    if config is not None:
        (folder / "config.yaml").write_text(yaml.safe_dump(config))
    return folder


def test_seeds_group_into_mean_and_sample_std_and_scales_stay_apart(tmp_path):
    values = [0.11, 0.15, 0.2]
    for seed, v in enumerate(values):
        fake_run(tmp_path / f"s{seed}", "fjl", "deeplab", seed=seed, zoo="fjl-deep", mIoU=v)
    fake_run(tmp_path / "paper", "fjl", "deeplab", zoo="fjl-deep", scale="paper", data="sunrgbd", mIoU=0.3)
    found = collect([tmp_path])
    groups = {(r.name, r.scale): r for r in found.records}
    assert set(groups) == {("fjl-deep", "quick"), ("fjl-deep", "paper")}
    stat = groups[("fjl-deep", "quick")].stat("mIoU")
    assert stat.n == 3 and stat.mean == pytest.approx(np.mean(values)) and stat.std == pytest.approx(np.std(values, ddof=1))
    assert groups[("fjl-deep", "paper")].stat("mIoU") == Stat(0.3, None, 1)
    table = build_table(SPECS["table3"], found.records, load_zoo())
    md = to_markdown(table)
    assert md_value(md, "FJL Deep [quick/synthetic]", "mIoU") == f"{np.mean(values):.4f} ± {np.std(values, ddof=1):.4f}"
    assert md_value(md, "FJL Deep [paper/sunrgbd]", "mIoU Δ") == f"{0.3 - PAPER['fjl-deep']['table3']['mIoU']:+.4f}"


def test_runs_without_zoo_name_match_by_overrides_else_go_to_other_runs(tmp_path):
    fake_run(tmp_path / "a", "fjl", "deeplab", overrides=["+pipeline=fjl", "+seg=deeplab", "seed=3", "trainer=gpu"])
    fake_run(tmp_path / "b", "ours", "deeplab", overrides=["+pipeline=ours", "+seg=deeplab", "pipeline.alpha=0.5"],
             config={"pipeline": {"alpha": 0.5}})
    fake_run(tmp_path / "c", "fjl", "deeplab", overrides=["+pipeline=fjl", "+seg=deeplab", "pipeline.alpha=0.9"],
             mIoU=0.25)
    fake_run(tmp_path / "d", "sr_pretrain", "deeplab")  # a stage with no entry: left out, with a note
    found = collect([tmp_path])
    assert sorted(str(r.name) for r in found.records) == ["None", "fjl-deep", "ours-alpha0.5"]
    assert "left out 1 stage result(s) that are no zoo entry (1 sr_pretrain)" in found.notes
    tables = {t.name: t for t in build_tables(found.records, load_zoo())}
    alpha_md = to_markdown(tables["table11"])
    assert md_value(alpha_md, "Ours alpha=0.5", "alpha") == "0.50"
    assert md_value(alpha_md, "Ours alpha=0.5", "alpha paper") == "0.50"
    other = to_markdown(tables["other"])
    assert md_value(other, "fjl × deeplab (pipeline.alpha=0.9)", "mIoU") == "0.2500"
    assert md_value(other, "fjl × deeplab (pipeline.alpha=0.9)", "mIoU paper") == DASH


def test_eval_folders_fill_the_zeroshot_table6_grouped_by_eval_data(tmp_path):
    fake_run(tmp_path / "e1", "fjl", "deeplab", zoo="fjl-deep", eval_data="realworld", mIoU=0.21, mAcc=0.33)
    fake_run(tmp_path / "e2", "fjl", "deeplab", zoo="fjl-deep", eval_data="nyuv2", mIoU=0.12)
    fake_run(tmp_path / "e3", "ours", "sam", zoo="ours-sam", eval_data="realworld", mIoU=0.05)
    found = collect([tmp_path])
    tables = {t.name: t for t in build_tables(found.records, load_zoo())}
    zs = to_markdown(tables["table6"])
    paper = PAPER["fjl-deep"]["table6"]
    assert md_value(zs, "FJL Deep [quick/realworld]", "mIoU") == "0.2100"
    assert md_value(zs, "FJL Deep [quick/realworld]", "mAcc Δ") == f"{0.33 - paper['mAcc']:+.4f}"
    assert md_value(zs, "FJL Deep [quick/nyuv2]", "mIoU paper") == f"{paper['mIoU']:.4f}"
    assert md_value(zs, "Ours SAM (ulrzoo) [quick/realworld]", "mIoU") == "0.0500"
    assert md_value(zs, "Ours", "mIoU") == DASH  # the paper's row, not evaluated
    assert md_value(to_markdown(tables["table3"]), "FJL Deep", "mIoU") == DASH  # evaluations are not test runs
    assert "realworld" in tables["table6"].caption and "90 images" in tables["table6"].caption
    assert tables["table6"].title.startswith("Table 6: zero-shot")


def test_evaluations_on_the_models_own_data_set_are_not_zero_shot(tmp_path):
    """`ulrzoo eval` on the data set the model was trained on (a larger test split) is its own table, not
    Table 6 with the paper's real-world numbers beside it."""
    fake_run(tmp_path / "big", "fjl", "deeplab", zoo="fjl-deep", eval_data="synthetic", mIoU=0.27)
    fake_run(tmp_path / "zs", "fjl", "deeplab", zoo="fjl-deep", eval_data="realworld", mIoU=0.21)
    found = collect([tmp_path])
    assert sorted((r.kind, r.data) for r in found.records) == [("eval", "realworld"), ("in_domain", "synthetic")]
    tables = {t.name: t for t in build_tables(found.records, load_zoo())}
    zs, own = to_markdown(tables["table6"]), to_markdown(tables["in_domain"])
    assert md_value(zs, "FJL Deep", "mIoU") == "0.2100" and "synthetic" not in zs
    assert md_value(own, "FJL Deep", "mIoU") == "0.2700" and md_value(own, "FJL Deep", "mIoU paper") == DASH


def test_missing_metrics_are_dashes_in_every_writer(tmp_path):
    fake_run(tmp_path / "r", "pp", "deeplab", zoo="pp-deep", seconds=None)
    table = build_table(SPECS["table4"], collect([tmp_path]).records, load_zoo())
    md, text, tex = to_markdown(table), to_csv(table), to_latex(table)
    assert md_value(md, "PP Deep", "LPIPS") == DASH and md_value(md, "PP Deep", "ARI") == DASH
    assert md_value(md, "PP Deep", "PSNR") == "20.00" and md_value(md, "PP Deep", "PSNR Δ") == f"{20.0 - 20.03:+.2f}"
    rows = list(csv.DictReader(io.StringIO(text)))
    lp = csv_cell(rows, "pp-deep", "lpips")
    assert lp["ours_mean"] == lp["diff"] == "" and float(lp["paper"]) == PAPER["pp-deep"]["table4"]["lpips"]
    assert "no lpips_weights given" in md
    check_tabular(tex)
    assert "---" in tex
    t3 = to_markdown(build_table(SPECS["table3"], collect([tmp_path]).records, load_zoo()))
    assert md_value(t3, "PP Deep", "s/img") == DASH and md_value(t3, "PP Deep", "mIoU") == "0.1000"


def test_table_rows_follow_the_papers_order():
    table3 = build_table(SPECS["table3"], [], load_zoo())
    families = ["PP-384", "PP", "SR+PP", "MMT-SR", "MMT-Seg", "FJL"]
    expected = [f"{f} {s}" for f in families for s in ("SAM", "DF", "Deep")] + ["Ours w/o SAD", "Ours w/o AFE", "Ours"]
    assert [r.label for r in table3.rows] == expected
    table5 = build_table(SPECS["table5"], [], load_zoo(), paper_references())
    assert table5.rows[-1].label == "GT RGB" and table5.rows[-1].cells["MPICD"].paper == 0.2524  # reference.md
    assert "no runs yet" in table3.caption


def test_privacy_scores_fill_table8_and_the_tradeoff_figure(tmp_path):
    fake_run(tmp_path / "o32", "ours", "deeplab", zoo="ours-32", mIoU=0.2,
             privacy={"P_non": 0.8, "segmentation": {"mIoU": 0.11, "mAcc": 0.21}},
             config={"degrade": {"lr_size": 32}, "pipeline": {"sr_from": "stage", "alpha": 0.3}})
    records = collect([tmp_path / "o32"]).records
    table = build_table(SPECS["table8"], records, load_zoo())
    md = to_markdown(table)
    assert md_value(md, "Ours-32", "P-non") == "0.8000" and md_value(md, "Ours-32", "input px") == "32"
    assert md_value(md, "Ours-32", "P-non Δ") == f"{0.8 - PAPER['ours-32']['table8']['P_non']:+.4f}"
    assert md_value(md, "Ours-32", "mIoU") == "0.1100"     # zero-shot on the privacy set, not the test split's .2
    assert md_value(md, "PP-384 SAM", "input px paper") == "384"
    assert not any("privacy evaluation has not run" in n for n in table.notes)
    with_ours = privacy_figure(records, load_zoo(), tmp_path / "fig" / "privacy")
    assert NO_PRIVACY not in with_ours.message and "1 of ours" in with_ours.message
    fake_run(tmp_path / "o8", "ours", "deeplab", zoo="ours-8")
    none = privacy_figure(collect([tmp_path / "o8"]).records, load_zoo(), tmp_path / "fig2" / "privacy")
    assert NO_PRIVACY in none.message and none.paths[0].stat().st_size > 0


def test_pareto_front_by_hand():
    points = [(0.2, 0.4), (0.6, 0.3), (1.0, 0.27), (1.0, 0.16), (0.5, 0.2), (0.6, 0.3)]
    # (1.0, .16) loses to (1.0, .27); (.5, .2) loses to (.6, .3); equal points do not dominate each other
    assert pareto_front(points) == [0, 1, 5, 2]


def test_corrupt_results_json_is_named_and_the_command_fails(tmp_path):
    fake_run(tmp_path / "good", "pp", "deeplab", zoo="pp-deep")
    bad = tmp_path / "bad" / "results.json"
    bad.parent.mkdir()
    bad.write_text('{"run": {"pipeline": ')
    with pytest.raises(ReportInputError, match=re.escape(str(bad))):
        collect([tmp_path])
    rc, _, err = run_report(tmp_path, f"out={tmp_path / 'rep'}", "zoo_readme=none")
    assert rc == 2 and str(bad) in err and "corrupt" in err
    bad.write_text('{"test": {}}')
    with pytest.raises(ReportInputError, match="lacks \\['run'\\]"):
        collect([tmp_path / "bad"])
    with pytest.raises(ReportInputError, match="not a folder"):
        collect([tmp_path / "nowhere"])


def test_qualitative_grid_from_fake_samples_and_bad_samples_skipped(tmp_path):
    rng = np.random.default_rng(0)
    k, h, s = 3, 4, 8
    hr = fake_run(tmp_path / "hr", "hr_seg", "deeplab", zoo="pp384-deep")
    np.savez(hr / "samples.npz", names=np.array(["a", "b", "c"]), lr=rng.integers(0, 255, (k, 3, s, s), dtype=np.uint8),
             pred=rng.integers(0, 14, (k, s, s), dtype=np.uint8), label=rng.integers(0, 14, (k, s, s), dtype=np.uint8))
    pp = fake_run(tmp_path / "pp", "pp", "deeplab", zoo="pp-deep")
    np.savez(pp / "samples.npz", names=np.array(["c", "b"]), lr=rng.integers(0, 255, (2, 3, h, h), dtype=np.uint8),
             sr=rng.integers(0, 255, (2, 3, s, s), dtype=np.uint8),
             pred=rng.integers(0, 14, (2, s, s), dtype=np.uint8), label=rng.integers(0, 14, (2, s, s), dtype=np.uint8))
    bad = fake_run(tmp_path / "bad", "fjl", "deeplab", zoo="fjl-deep")
    np.savez(bad / "samples.npz", names=np.array(["a"]), lr=np.zeros((2, 3, h, h), np.uint8),
             label=np.zeros((1, s, s), np.uint8))
    outcome = qualitative_figure(collect([tmp_path]).records, tmp_path / "fig" / "qualitative")
    assert "2 images × 2 methods" in outcome.message and "'lr' has shape (2, 3, 4, 4)" in outcome.message
    assert [p.suffix for p in outcome.paths] == [".png", ".pdf"] and all(p.stat().st_size > 1000 for p in outcome.paths)
    none = qualitative_figure(collect([tmp_path / "bad"]).records, tmp_path / "fig2" / "q")
    assert none.paths == [] and "skipped" in none.message


def test_latex_escape():
    assert latex_escape("a_b & 5% #1 — ± Δ") == r"a\_b \& 5\% \#1 --- $\pm$ $\Delta$"


# --- the report's safety: no runs is an error, the committed README is written only when asked ----------------


@pytest.fixture
def zoo_copy(tmp_path, monkeypatch):
    """The zoo file and its README copied to tmp, the registry pointed at the copy, the cwd moved to tmp: a report
    that wrongly wrote the README by default would hit the copy (checked), never the committed file."""
    from ulrzoo.report.readme import default_readme_path
    from ulrzoo.zoo import registry

    committed = default_readme_path()
    home = tmp_path / "pkg" / "baselines"
    home.mkdir(parents=True)
    (home / "zoo.yaml").write_bytes(Path(ZOO_FILE).read_bytes())
    (home / "README.md").write_bytes(committed.read_bytes())
    monkeypatch.setattr(registry, "ZOO_FILE", home / "zoo.yaml")
    cwd = tmp_path / "cwd"
    (cwd / "baselines").mkdir(parents=True)
    monkeypatch.chdir(cwd)
    assert default_readme_path() == home / "README.md"
    return {"committed": committed, "committed_bytes": committed.read_bytes(), "copy": home / "README.md",
            "zoo": home / "zoo.yaml", "cwd": cwd}


def _readmes_untouched(zc) -> None:
    assert zc["committed"].read_bytes() == zc["committed_bytes"]
    assert zc["copy"].read_bytes() == zc["committed_bytes"]
    assert not (zc["cwd"] / "baselines" / "README.md").exists() and not (zc["cwd"] / "README.md").exists()


def test_a_report_on_folders_without_runs_fails_and_writes_nothing(tmp_path, zoo_copy):
    empty = tmp_path / "empty"
    empty.mkdir()
    crashed = tmp_path / "sweep" / "crashed"
    crashed.mkdir(parents=True)
    (crashed / "config.yaml").write_text("seed: 0\n")
    stage_only = tmp_path / "stages"
    fake_run(stage_only / "sr", "sr_pretrain", "deeplab")  # a stage result is no run of the report
    for dirs in ([empty], [crashed.parent], [stage_only], [empty, crashed.parent]):
        out = tmp_path / f"out-{len(dirs)}-{dirs[0].name}"
        rc, stdout, err = run_report(*dirs, f"out={out}")
        assert rc == 2 and stdout == "", err
        assert "no run to report under" in err and all(str(d) in err for d in dirs), err
        assert not out.exists()
        _readmes_untouched(zoo_copy)
    assert "crashed" in run_report(crashed.parent, f"out={tmp_path / 'o'}")[2]  # the unfinished run is named
    assert "1 sr_pretrain" in run_report(stage_only, f"out={tmp_path / 'o'}")[2]  # and the stage left out


def test_the_zoo_readme_is_written_only_when_asked(tmp_path, zoo_copy):
    runs = tmp_path / "runs"
    fake_run(runs / "a", "pp", "deeplab", zoo="pp-deep")
    out = tmp_path / "rep"
    rc, stdout, err = run_report(runs, f"out={out}")
    assert rc == 0, err
    _readmes_untouched(zoo_copy)
    printed = [Path(p) for p in stdout.split()]
    assert out / "report.md" in printed and not any(p.name == "README.md" for p in printed)
    assert "Zoo README" not in (out / "report.md").read_text()
    asked = tmp_path / "mine" / "README.md"
    rc, stdout, err = run_report(runs, "--out", out, "--zoo-readme", asked)   # the old flags, for one release
    assert rc == 0, err
    assert f"warning: --out is deprecated; use out={out}" in err
    assert f"warning: --zoo-readme is deprecated; use zoo_readme={asked}" in err
    assert asked in [Path(p) for p in stdout.split()] and "| `pp-deep` |" in asked.read_text()
    assert f"Zoo README: `{asked}`" in (out / "report.md").read_text()
    _readmes_untouched(zoo_copy)


def test_table_files_carry_the_papers_numbers_and_old_ones_are_flagged(tmp_path, zoo_copy):
    runs = tmp_path / "runs"
    fake_run(runs / "a", "pp", "deeplab", zoo="pp-deep")
    out = tmp_path / "rep"
    (out / "tables").mkdir(parents=True)
    (out / "tables" / "zeroshot.md").write_text("from an older report\n")
    rc, _, err = run_report(runs, f"out={out}")
    assert rc == 0, err
    names = sorted(p.stem for p in (out / "tables").glob("*.md"))
    assert names == sorted(["table3", "table4", "table5", "table6", "in_domain", "table8", "table11", "ours", "other",
                            "zeroshot"])
    assert "zeroshot.md are from an older report" in err and "zeroshot is table6" in err
    titles = {n: (out / "tables" / f"{n}.md").read_text().splitlines()[0] for n in names if n.startswith("table")}
    assert titles == {"table3": "## Table 3: mIoU, mAcc and inference time",
                      "table4": "## Table 4: image and region metrics of the best of each family",
                      "table5": "## Table 5: MPICD of the SR outputs",
                      "table6": "## Table 6: zero-shot evaluation",
                      "table8": "## Table 8: privacy-segmentation trade-off across input resolutions",
                      "table11": "## Table 11: alpha ablation, mIoU and mAcc vs the CE weight alpha"}


def _old_numbering(zoo_yaml: dict, keep_names: bool) -> dict:
    """The zoo as it was before the keys followed the paper: table4/5 called table5/6 (and, with keep_names,
    table6/8/11 called zeroshot/resolution/alpha; without, those tables dropped)."""
    back = {"table4": "table5", "table5": "table6"}
    if keep_names:
        back.update({"table6": "zeroshot", "table8": "resolution", "table11": "alpha"})
    data = {"references": {back[t]: v for t, v in zoo_yaml["references"].items()}, "entries": []}
    for e in zoo_yaml["entries"]:
        tables = [back.get(t, t) for t in e["tables"] if t in back or t in ("table3", "ours")]
        paper = {back.get(t, t): v for t, v in (e.get("paper") or {}).items() if t in back or t == "table3"}
        data["entries"].append({**e, "tables": tables, "paper": paper})
    return data


def test_a_zoo_file_with_the_old_table_keys_fails_naming_the_new_key(tmp_path, zoo_copy):
    runs = tmp_path / "runs"
    fake_run(runs / "a", "pp", "deeplab", zoo="pp-deep")
    zoo_copy["zoo"].write_text(yaml.safe_dump(_old_numbering(ZOO_YAML, keep_names=True)))
    rc, _, err = run_report(runs, f"out={tmp_path / 'r1'}")
    assert rc == 2 and "entry 'pp384-sam' names tables ['resolution']" in err, err  # the first old key
    assert all(f"{old} is now {new}" in err for old, new in
               (("zeroshot", "table6"), ("resolution", "table8"), ("alpha", "table11"))), err
    # Only table5/table6 (valid names, old meaning): the registry accepts them, the report refuses them.
    zoo_copy["zoo"].write_text(yaml.safe_dump(_old_numbering(ZOO_YAML, keep_names=False)))
    rc, _, err = run_report(runs, f"out={tmp_path / 'r2'}")
    assert rc == 2, err
    assert "entry 'pp-deep': paper numbers ARI, BF, covering, fid, lpips, mAcc, mIoU, psnr, ssim under table5" in err
    assert "Table 5 reports MPICD; it belongs under table4" in err
    assert "entry 'pp-deep': paper numbers MPICD under table6 (Table 6 reports mIoU, mAcc; it belongs under table5)" in err
    # 6 Table 4 methods (reference.md) x 2 old tables + the GT RGB reference row = 13
    assert "table5 is now table4, table6 is now table5" in err and "(13 in all)" in err
    assert not (tmp_path / "r2").exists()
    _readmes_untouched(zoo_copy)
    zoo_copy["zoo"].write_bytes(Path(ZOO_FILE).read_bytes())  # the committed zoo again; now an old reference row
    with pytest.raises(ReportInputError, match=r"references table6 'GT RGB': paper numbers MPICD under table6 "
                                               r"\(Table 6 reports mIoU, mAcc; it belongs under table5\)"):
        check_paper_numbers(load_zoo(), {"table6": {"GT RGB": {"MPICD": 0.2524}}})
    check_paper_numbers(load_zoo(), paper_references())  # the committed zoo file passes


# --- issue 26: the zoo README's hand-written text, where the report writes by default, a folder it cannot write --


def test_the_zoo_readme_keeps_its_hand_written_text_outside_the_markers(tmp_path, zoo_copy):
    runs = tmp_path / "runs"
    fake_run(runs / "a", "pp", "deeplab", zoo="pp-deep", mIoU=0.4321)
    committed = zoo_copy["copy"].read_text()   # the committed README: hand paragraphs, then one marked part
    assert committed.count("<!-- generated:begin -->") == committed.count("<!-- generated:end -->") == 1
    head, tail = committed.split("<!-- generated:begin -->")[0], committed.split("<!-- generated:end -->")[1]
    assert "**This table:**" in head and "**Older quick results:**" in head   # the hand-written paragraphs
    rc, _, err = run_report(runs, f"out={tmp_path / 'rep'}", f"zoo_readme={zoo_copy['copy']}")
    assert rc == 0, err
    text = zoo_copy["copy"].read_text()
    assert text.startswith(head) and text.endswith(tail)   # byte for byte
    inside = text[len(head):len(text) - len(tail)]
    assert "| `pp-deep` |" in inside and "0.4321" in inside and "**This table:**" not in inside
    assert "0.4321" not in committed

    new = tmp_path / "new" / "README.md"   # a new file: the title, then the marked part
    assert run_report(runs, f"out={tmp_path / 'rep'}", f"zoo_readme={new}")[0] == 0
    assert new.read_text().startswith("# The baseline zoo\n\n<!-- generated:begin -->\n")
    assert new.read_text().endswith("<!-- generated:end -->\n")


def test_a_readme_without_markers_is_refused_and_nothing_is_written(tmp_path):
    runs = tmp_path / "runs"
    fake_run(runs / "a", "pp", "deeplab", zoo="pp-deep")
    mine = tmp_path / "README.md"
    mine.write_text("# My zoo\n\nHand-written notes that must survive.\n")
    out = tmp_path / "rep"
    rc, stdout, err = run_report(runs, f"out={out}", f"zoo_readme={mine}")
    assert rc == 2 and stdout == "" and len(err.strip().splitlines()) == 1, err
    assert f"zoo_readme={mine}" in err and "<!-- generated:begin -->" in err
    assert mine.read_text() == "# My zoo\n\nHand-written notes that must survive.\n" and not out.exists()


def test_the_default_out_is_under_ulrzoo_output_or_paths_output_dir(tmp_path, monkeypatch):
    runs = tmp_path / "runs"
    fake_run(runs / "a", "pp", "deeplab", zoo="pp-deep")
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.setenv("ULRZOO_OUTPUT", str(tmp_path / "env"))
    rc, stdout, err = run_report(runs)
    assert rc == 0, err
    assert (tmp_path / "env" / "reports" / "latest" / "report.md").is_file()
    assert str(tmp_path / "env" / "reports" / "latest" / "report.md") in stdout.split()
    assert run_report(runs, f"paths.output_dir={tmp_path / 'set'}")[0] == 0
    assert (tmp_path / "set" / "reports" / "latest" / "tables" / "table3.md").is_file()
    monkeypatch.delenv("ULRZOO_OUTPUT")
    assert run_report(runs)[0] == 0 and (cwd / "outputs" / "reports" / "latest" / "report.md").is_file()
    assert sorted(p.name for p in cwd.iterdir()) == ["outputs"]   # no reports/ in the working directory


def test_an_out_that_cannot_be_written_is_one_line_and_nothing_is_half_written(tmp_path):
    runs = tmp_path / "runs"
    fake_run(runs / "a", "pp", "deeplab", zoo="pp-deep")
    blocker = tmp_path / "file"
    blocker.write_text("")   # a folder below a file cannot be made (root ignores permission bits)
    rc, stdout, err = run_report(runs, f"out={blocker / 'rep'}")
    assert rc == 2 and stdout == "" and err.strip().splitlines() == [
        f"error: out={blocker / 'rep'}: cannot write there ({blocker} is not a folder); nothing was written: "
        "choose another out="]
    out = tmp_path / "rep"
    rc, stdout, err = run_report(runs, f"out={out}", f"zoo_readme={blocker / 'README.md'}")
    assert rc == 2 and "zoo_readme=" in err and len(err.strip().splitlines()) == 1 and not out.exists()


def test_table8_p_non_carries_the_evaluations_wilson_interval(tmp_path):
    fake_run(tmp_path / "o16", "ours", "deeplab", zoo="ours", mIoU=0.2,
             privacy={"P_non": 0.75, "ci95": [0.6, 0.86], "n": 130, "segmentation": {"mIoU": 0.1, "mAcc": 0.2}},
             config={"degrade": {"lr_size": 16}, "pipeline": {"sr_from": "stage", "alpha": 0.3}})
    records = collect([tmp_path / "o16"]).records
    md = to_markdown(build_table(SPECS["table8"], records, load_zoo()))
    assert md_value(md, "Ours", "P-non") == "0.7500 [0.60, 0.86]"
