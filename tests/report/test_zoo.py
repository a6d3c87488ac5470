"""The baseline zoo: the registry against the paper's tables, and the `ulrzoo zoo` command."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ulrzoo.cli.zoo import format_list, main, run_argv
from ulrzoo.config.validation import compose, validate
from ulrzoo.zoo.registry import ZooError, entries_in, get_entry, load_zoo, match_run

# Table 3 as /work/shared/reference.md gives it (the paper's numbers): input, type, seg, mIoU, mAcc, seconds.
PAPER_TABLE3 = """
384 | PP | SAM | .4201 | .5426 | .0821
384 | PP | DF | .4103 | .5352 | .2201
384 | PP | Deep | .4194 | .5369 | .0075
16 | PP | SAM | .0359 | .0468 | .0800
16 | PP | DF | .0560 | .1878 | .2178
16 | PP | Deep | .0716 | .1478 | .0075
16 | SR+PP | SAM | .0757 | .0935 | .1263
16 | SR+PP | DF | .1387 | .2157 | .2791
16 | SR+PP | Deep | .1241 | .1703 | .0542
16 | MMT-SR | SAM | .1450 | .2073 | .1305
16 | MMT-SR | DF | .1311 | .1885 | .2873
16 | MMT-SR | Deep | .1640 | .2348 | .0577
16 | MMT-Seg | SAM | .2736 | .3835 | .1298
16 | MMT-Seg | DF | .2855 | .3901 | .2699
16 | MMT-Seg | Deep | .2580 | .3480 | .0576
16 | FJL | SAM | .2317 | .3315 | .1335
16 | FJL | DF | .2568 | .3603 | .2878
16 | FJL | Deep | .2575 | .3601 | .0559
16 | FJL | Ours w/o SAD | .2824 | .4208 | .0577
16 | FJL | Ours w/o AFE | .3021 | .4503 | .0525
16 | FJL | Ours | .3101 | .4620 | .0567
"""
# reference.md's zero-shot line (the paper's Table 6): PP-SAM .0456/.0792, SR+PP-DF .1113/.1885, ...
PAPER_ZEROSHOT = {"pp-sam": (0.0456, 0.0792), "srpp-df": (0.1113, 0.1885), "mmtsr-deep": (0.1650, 0.2699),
                  "mmtseg-df": (0.2622, 0.3873), "fjl-deep": (0.2391, 0.3648), "ours": (0.3177, 0.4608)}
# reference.md section 1, the paper's Table 4: PSNR SSIM LPIPS FID ARI Cov BF mIoU mAcc, best of each family.
PAPER_TABLE4 = """
pp-deep | 20.03 | .6124 | .7088 | 263.78 | .1220 | .3666 | .0514 | .0716 | .1478
srpp-df | 20.02 | .5598 | .5631 | 218.27 | .3370 | .4928 | .1175 | .1387 | .2157
mmtsr-deep | 15.91 | .4382 | .5151 | 104.43 | .2885 | .4540 | .1303 | .1640 | .2348
mmtseg-df | 20.02 | .5598 | .5631 | 218.27 | .3704 | .5000 | .1377 | .2855 | .3901
fjl-deep | 12.22 | .3218 | .5839 | 100.94 | .3524 | .4917 | .1452 | .2575 | .3601
ours | 15.07 | .4059 | .4892 | 242.73 | .4010 | .5271 | .1359 | .3101 | .4620
"""
TABLE4_KEYS = ("psnr", "ssim", "lpips", "fid", "ARI", "covering", "BF", "mIoU", "mAcc")
# Table 5 (MPICD), Table 8 (input side, mIoU, mAcc, readability-aware P-non) and Table 11 (alpha ablation).
PAPER_TABLE5 = {"pp-deep": 0.2429, "srpp-df": 0.2284, "mmtsr-deep": 0.3429, "mmtseg-df": 0.2284, "fjl-deep": 0.2765,
                "ours": 0.3248}
PAPER_TABLE8 = {"pp384-sam": (None, 0.3555, 0.4597, 0.2692), "ours": (16, 0.2719, 0.3970, 1.0),
                "ours-8": (8, 0.1617, 0.2921, 1.0), "ours-32": (32, 0.2979, 0.4193, 0.6615)}
PAPER_TABLE11 = {"ours-alpha0.1": (0.1, 0.2775, 0.3845), "ours": (0.3, 0.3101, 0.4620),
                 "ours-alpha0.5": (0.5, 0.2678, 0.3580), "ours-alpha0.7": (0.7, 0.2594, 0.3403)}
SEG_OF_PAPER = {"SAM": "sam", "DF": "dformer", "Deep": "deeplab"}
PIPELINE_OF_PAPER = {"PP": "pp", "SR+PP": "sr_pp", "MMT-SR": "mmt_sr", "MMT-Seg": "mmt_seg", "FJL": "fjl"}


def _paper_rows() -> list[tuple[str, str, str, float, float, float]]:
    rows = []
    for line in PAPER_TABLE3.strip().splitlines():
        size, kind, seg, miou, macc, secs = (c.strip() for c in line.split("|"))
        rows.append((size, kind, seg, float(miou), float(macc), float(secs)))
    return rows


def test_zoo_file_validates_and_every_entry_composes():
    zoo = load_zoo()
    assert len(zoo) == 38 and len(set(e.identity for e in zoo.values())) == 38
    for entry in zoo.values():
        cfg = compose([*entry.overrides, f"zoo={entry.name}"])
        validate(cfg)
        assert (cfg.pipeline.name, cfg.seg.name, cfg.zoo) == (entry.pipeline, entry.seg, entry.name)
        if entry.seg == "sam":  # the SAM rows exist with both heads: `-dec` is SAM's mask decoder
            assert cfg.seg.head == ("sam_decoder" if entry.name.endswith("-dec") else "conv")


def test_table3_has_the_papers_21_rows_in_order():
    rows, entries = _paper_rows(), entries_in("table3")
    assert len(rows) == len(entries) == 21
    for (size, kind, seg, miou, macc, secs), entry in zip(rows, entries):
        numbers = entry.paper["table3"]
        assert (numbers["mIoU"], numbers["mAcc"], numbers["seconds_per_image"]) == (miou, macc, secs), entry.name
        if seg.startswith("Ours"):  # the method and its ablations: DeepLabV3+ trained with the method's recipe
            assert (entry.pipeline, entry.seg, entry.label) == ("ours", "deeplab", seg)
        elif size == "384":
            assert (entry.pipeline, entry.seg, entry.label) == ("hr_seg", SEG_OF_PAPER[seg], f"PP-384 {seg}")
        else:
            assert (entry.pipeline, entry.seg, entry.label) == (PIPELINE_OF_PAPER[kind], SEG_OF_PAPER[seg], f"{kind} {seg}")


def test_match_run_round_trips_every_entry():
    zoo = load_zoo()
    for entry in zoo.values():
        recorded = [f"zoo={entry.name}", "+sweep=table3", "seed=3", "scale=paper", "trainer=gpu",
                    "trainer.devices=1", "paths.output_dir=/tmp/x", "logger.wandb.enabled=false", *entry.overrides]
        assert match_run(recorded, zoo) is entry
        assert match_run([*entry.overrides, "optim.lr=0.5"], zoo) is None  # a different training is no entry


def test_get_entry_names_close_matches():
    with pytest.raises(ZooError, match=r"no zoo entry 'ours-wo-sadd'.*Did you mean ours-wo-sad"):
        get_entry("ours-wo-sadd")


def test_list_shows_every_entry_with_its_first_tables_numbers(capsys):
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    by_name = {line.split()[0]: line for line in lines[1:-1]}
    assert list(by_name) == list(load_zoo())
    assert lines[0].split()[:5] == ["name", "label", "tables", "mIoU", "mAcc"]
    assert "0.3101  0.4620  +pipeline=ours +seg=deeplab" in by_name["ours"]          # Table 3: Ours
    assert "0.4201  0.5426  +pipeline=hr_seg +seg=sam" in by_name["pp384-sam"]
    assert "0.1617  0.2921" in by_name["ours-8"]      # first (only) table: Table 8, the resolution trade-off
    assert by_name["ours-sam"].split()[-4:] == ["-", "-", "+pipeline=ours", "+seg=sam"]   # not in the paper


def test_list_of_one_table_shows_that_tables_numbers(capsys):
    assert main(["list", "table=table6"]) == 0
    lines = capsys.readouterr().out.splitlines()[1:-1]
    assert [line.split()[0] for line in lines] == list(PAPER_ZEROSHOT)
    for line in lines:
        miou, macc = PAPER_ZEROSHOT[line.split()[0]]
        assert f"{miou:.4f}  {macc:.4f}" in line


def test_list_takes_the_old_table_flag_for_one_release_with_a_warning(capsys):
    assert main(["list", "table=table6"]) == 0
    new = capsys.readouterr().out
    assert main(["list", "--table", "table6"]) == 0
    captured = capsys.readouterr()
    assert captured.out == new
    assert captured.err.strip() == "warning: --table is deprecated; use table=table6"


def test_tables_4_5_8_11_hold_the_papers_numbers_under_the_papers_table_numbers():
    t4 = [[c.strip() for c in line.split("|")] for line in PAPER_TABLE4.strip().splitlines()]
    assert [e.name for e in entries_in("table4")] == [row[0] for row in t4]
    for row in t4:
        assert get_entry(row[0]).paper["table4"] == dict(zip(TABLE4_KEYS, map(float, row[1:]))), row[0]
    assert {e.name: e.paper["table5"] for e in entries_in("table5")} == {n: {"MPICD": v} for n, v in PAPER_TABLE5.items()}
    assert sorted(e.name for e in entries_in("table8")) == sorted(PAPER_TABLE8)
    for name, (side, miou, macc, p_non) in PAPER_TABLE8.items():
        expected = {"mIoU": miou, "mAcc": macc, "P_non": p_non, **({"lr": side} if side else {})}
        assert get_entry(name).paper["table8"] == expected, name
    assert [e.name for e in entries_in("table11")] == ["ours", "ours-alpha0.1", "ours-alpha0.5", "ours-alpha0.7"]
    for name, (alpha, miou, macc) in PAPER_TABLE11.items():
        assert get_entry(name).paper["table11"] == {"alpha": alpha, "mIoU": miou, "mAcc": macc}, name


def test_old_table_keys_are_refused_naming_the_new_key(tmp_path, capsys):
    for old, new in (("zeroshot", "table6"), ("resolution", "table8"), ("alpha", "table11")):
        with pytest.raises(ZooError, match=f"unknown table '{old}'.*{old} is now {new}"):
            entries_in(old)
        assert main(["list", f"table={old}"]) == 2   # a usage error: invalid choice, listing the new keys
        assert "table6" in capsys.readouterr().err
    bad = tmp_path / "zoo.yaml"
    bad.write_text("entries:\n  - {name: x, label: X, overrides: [+pipeline=pp, +seg=deeplab], tables: [zeroshot],\n"
                   "     paper: {zeroshot: {mIoU: 0.1}}}\n")
    with pytest.raises(ZooError, match=r"names tables \['zeroshot'\].*zeroshot is now table6"):
        load_zoo(bad)


def test_show_prints_overrides_command_and_every_table(capsys):
    assert main(["show", "ours-wo-sad"]) == 0
    out = capsys.readouterr().out
    assert "overrides: +pipeline=ours +seg=deeplab disc=rgb" in out
    assert "command:   python -m ulrzoo +pipeline=ours +seg=deeplab disc=rgb zoo=ours-wo-sad" in out
    assert "table3: mIoU 0.2824  mAcc 0.4208  seconds_per_image 0.0577" in out
    assert main(["show", "mmtseg-df"]) == 0
    out = capsys.readouterr().out
    assert [line.split(":")[0].strip() for line in out.splitlines() if line.startswith("  ")] == \
        ["table3", "table4", "table5", "table6"]
    assert "fid 218.27" in out and "MPICD 0.2284" in out


def test_unknown_name_exits_2_with_close_matches(capsys):
    assert main(["show", "fjl-dep"]) == 2
    assert "Did you mean fjl-deep" in capsys.readouterr().err
    assert main(["run", "nope-nope"]) == 2


def test_run_arguments_user_override_wins():
    assert run_argv(get_entry("ours-wo-sad"), ["-m", "disc=sad", "seed=1,2"]) == \
        ["-m", "+pipeline=ours", "+seg=deeplab", "disc=sad", "zoo=ours-wo-sad", "seed=1,2"]
    # `seg=sam` on an entry that appends +seg: still appended, not two seg choices
    assert run_argv(get_entry("pp-deep"), ["seg=sam", "--cfg", "job"]) == \
        ["--cfg", "job", "+pipeline=pp", "+seg=sam", "zoo=pp-deep"]
    assert format_list([get_entry("pp-deep")]).splitlines()[1].split()[:2] == ["pp-deep", "PP"]


def test_run_executes_the_entry_and_records_it(tmp_path, tiny):
    over = [o for o in tiny(tmp_path) if not o.startswith("disc.")]   # pp has no discriminator
    env = {**os.environ, "WANDB_MODE": "disabled"}
    proc = subprocess.run([sys.executable, "-m", "ulrzoo", "zoo", "run", "pp-deep", *over], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "python -m ulrzoo +pipeline=pp +seg=deeplab zoo=pp-deep scale.hr=32" in proc.stderr
    results_path = Path(proc.stdout.strip().splitlines()[-1].removeprefix("results: "))
    results = json.loads(results_path.read_text())
    assert results_path.is_relative_to(tmp_path / "out")
    assert (results["run"]["zoo"], results["run"]["pipeline"], results["run"]["seg"]) == ("pp-deep", "pp", "deeplab")
    assert results["run"]["overrides"] == ["+pipeline=pp", "+seg=deeplab", "zoo=pp-deep", *over]
