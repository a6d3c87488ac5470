"""``ulrzoo weights [all=true] [hash=false] [overrides...]``: the pretrained files a run needs (its own
and its stages'), found or missing, where to put each and where to get it; ``all=true`` lists the registry.
Exit status 1 while a required file is missing (``weights.allow_random=false``), 2 on a config error.

``ulrzoo weights download NAME... | all=true [force=true] [overrides...]``: the one command that downloads
(opt-in; runs never do): each registry file into the folder its lookup reads, checked against its sha256."""

from __future__ import annotations

import sys
from pathlib import Path

from hydra.errors import HydraException
from omegaconf.errors import OmegaConfBaseException

from ulrzoo.cli.args import KeyValueArgs, UsageError, boolean, run_main
from ulrzoo.config.plan import Plan
from ulrzoo.config.validation import ConfigError, check_choices, compose
from ulrzoo.core.io import sha256_file
from ulrzoo.weights.download import DownloadError
from ulrzoo.weights.lookup import WeightNeed, locate, needed_weights, put_at, weight_settings
from ulrzoo.weights.registry import REGISTRY, WeightSpec, spec_for


def _describe_found(spec: WeightSpec, found, hashing: bool) -> list[str]:
    lines = [f"    found at:  {found.path}  ({found.where})"]
    if spec.folder:
        return lines + [f"    folder with {spec.marker}"]
    size = found.path.stat().st_size
    lines.append(f"    size:      {size} bytes ({size / 2**20:.1f} MiB)")
    if hashing:
        digest = sha256_file(found.path)
        expected = spec.sha256_prefix if found.path.name == spec.files[0] else spec.sha256
        verdict = ""
        if expected:
            verdict = ("  (matches the published sha256 prefix)" if digest.startswith(expected)
                       else f"  WARNING: the published sha256 starts with {expected}: corrupt or another version?")
        lines.append(f"    sha256:    {digest}{verdict}")
    return lines


def describe(need: WeightNeed, weights_dir: Path, allow_random: bool, hashing: bool) -> list[str]:
    where = f"  [{need.context}]" if need.context else ""
    if need.key is None:
        return [f"[n/a]     {need.config_key}{where}: not applicable: random init by design "
                "(no published file fits the configured architecture)"]
    spec = need.spec
    assert spec is not None   # need.key is set
    status = "found" if need.found else ("missing" if allow_random else "MISSING")
    lines = [f"[{status}]".ljust(10) + f"{spec.key}  <- {need.config_key}{where}",
             f"    what:      {spec.what}", f"    expected:  {' or '.join(spec.files)}"]
    if need.found:
        lines += _describe_found(spec, need.found, hashing)
    else:
        lines.append(f"    put it at: {put_at(spec, weights_dir)}")
        lines.append(f"    get it:    {spec.source}")
        if allow_random:
            lines.append("    (weights.allow_random=true: that part starts from random weights)")
    return lines


def run_needs(cfg, overrides: list[str]) -> list[WeightNeed]:
    """The run's files and those of the stages it takes parts from (needed unless a stage is cached)."""
    plan = Plan.from_config(cfg, overrides)
    needs = needed_weights(cfg, plan.config_parts)
    for stage in plan.stage_plans().values():
        stage_cfg = compose(list(stage.overrides))
        needs += needed_weights(stage_cfg, Plan.from_config(stage_cfg).config_parts,
                                context=f"stage {stage.name}, unless cached")
    seen, out = set(), []
    for need in needs:
        ident = (need.key, need.config_key) if need.key is None else need.key
        if ident not in seen:
            seen.add(ident)
            out.append(need)
    return out


def _list_all(overrides: list[str], hashing: bool) -> int:
    weights_dir, search_caches, _ = weight_settings(compose(overrides))
    print(f"ulrzoo pretrained files (weights_dir={weights_dir}, search_caches={str(search_caches).lower()})")
    for spec in REGISTRY.values():
        need = WeightNeed("", spec.key, spec, locate(spec, weights_dir, search_caches=search_caches))
        lines = describe(need, weights_dir, True, hashing)
        lines[0] = f"[{'found' if need.found else 'missing'}]".ljust(10) + spec.key
        lines.insert(2, f"    used by:   {spec.used_by}")
        print("\n".join(lines))
    print("timm_<model> keys work for any timm model with pretrained weights (Hugging Face cache layout).")
    return 0


ARGS = KeyValueArgs(
    "ulrzoo weights", optional={"all": (False, "list the whole registry"),
                                "hash": (True, "the sha256 of each found file (false: skip it)")},
    types={"all": boolean, "hash": boolean}, old_flags={"--all": "all=true", "--no-hash": "hash=false"},
    doc=__doc__, extra="overrides: the run's, +pipeline=P +seg=S [key=value ...] (with all=true: paths.weights_dir=...)")


DOWNLOAD = KeyValueArgs(
    "ulrzoo weights download NAME...", optional={"all": (False, "every registry file that can be downloaded"),
                                         "force": (False, "download again a file that is already present")},
    types={"all": boolean, "force": boolean}, old_flags={"--all": "all=true", "--force": "force=true"},
    doc="NAME...: registry keys (ulrzoo weights all=true lists them; timm_<model> works too). Each file goes "
        "where the lookup reads it (weights_dir, or the Hugging Face cache) and is checked against its sha256: "
        "a wrong hash deletes it and names both hashes. Exit status 1 when a download failed.",
    extra="overrides: paths.weights_dir=DIR (default $ULRZOO_WEIGHTS or ./weights)")


def main(argv: list[str] | None = None) -> int:
    """The CLI; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["download"]:
        # the bare words are registry keys; KeyValueArgs takes the key=value rest
        names = [a for a in argv[1:] if "=" not in a and not a.startswith(("-", "+", "~")) and a != "help"]
        rest = [a for a in argv[1:] if a not in names]
        return run_main(DOWNLOAD, lambda settings, overrides: _download(names, settings, overrides), rest,
                        errors=(ConfigError, HydraException, OmegaConfBaseException), runtime=(DownloadError,))
    return run_main(ARGS, _weights, argv, errors=(ConfigError, HydraException, OmegaConfBaseException))


def _download(names: list[str], settings: dict, overrides: list[str]) -> int:
    from ulrzoo.weights.download import download, how

    if settings["all"] == bool(names):
        raise UsageError("give the registry keys to download, or all=true (not both)")
    weights_dir, search_caches, _ = weight_settings(compose(overrides))
    specs = [spec_for(n) for n in names] if names else list(REGISTRY.values())
    failed = by_hand = 0
    for spec in specs:
        if how(spec) is None:
            by_hand += 1
            print(f"[by hand]  {spec.key}: {spec.source}  (put it at {put_at(spec, weights_dir)})")
            continue
        found = locate(spec, weights_dir, search_caches=search_caches)
        if found is not None and not settings["force"]:
            print(f"[present]  {spec.key}: {found.path}  ({found.where}; force=true downloads it again)")
            continue
        try:
            fetched = download(spec, weights_dir)
        except DownloadError as err:
            if names and len(specs) == 1:
                raise
            failed += 1
            print(f"[failed]   {err}", file=sys.stderr)
            continue
        print(f"[fetched]  {spec.key}: {fetched.path}\n    sha256:    {fetched.sha256}  ({fetched.checked})")
    if names and by_hand == len(specs):
        return 1   # nothing asked for can be downloaded: said above, per key
    print(f"summary: {len(specs) - failed - by_hand} present or fetched, {failed} failed, {by_hand} to get by hand")
    return 1 if failed else 0


def _weights(settings: dict, overrides: list[str]) -> int:
    hashing = settings["hash"]
    if settings["all"]:
        return _list_all(overrides, hashing)
    cfg = compose(overrides)
    check_choices(cfg)
    needs = run_needs(cfg, overrides)
    weights_dir, search_caches, allow_random = weight_settings(cfg)
    print(f"pretrained files for: {' '.join(overrides) or '(defaults)'}")
    print(f"  weights_dir={weights_dir}  search_caches={str(search_caches).lower()}  "
          f"allow_random={str(allow_random).lower()}")
    for need in needs:
        print("\n".join(describe(need, weights_dir, allow_random, hashing)))
    missing = [n for n in needs if n.missing]
    found = [n for n in needs if n.found]
    print(f"summary: {len(found)} found, {len(missing)} missing, "
          f"{sum(n.key is None for n in needs)} not applicable")
    if missing and not allow_random:
        print("a required file is missing: put it where shown, or set weights.allow_random=true", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
