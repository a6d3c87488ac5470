"""Every pretrained file ulrzoo knows, where to find it offline, and the check a run makes before it trains.

- ``REGISTRY``: key -> WeightSpec (file names, what it is, which config uses it, where to get it).
  ``timm_<model>`` keys beyond the listed ones are built on demand from timm's pretrained config.
- ``find_weight(key)``: the file in ``weights_dir``, else (unless ``search_caches=False``) in torch hub's
  checkpoint cache, else in the Hugging Face hub cache. Never the network.
- The config resolver ``${ulrzoo_weight:KEY}`` (registered in ulrzoo.config) turns a key into the found
  path, or None when the file is missing (the model then starts random, quietly: ``check_weights`` is what
  reports it, or refuses the run). A null key means "no published file fits this architecture": random
  init by design.
- ``check_weights(cfg)`` (called by ulrzoo.config.validate): one ConfigError listing every missing file
  when random init is not allowed, else ONE warning per run listing them.
- ``python -m ulrzoo.weights [overrides...]`` lists the files a run needs; ``--all`` the whole registry.
"""

from __future__ import annotations

import copy
import hashlib
import os
import re
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ulrzoo.config import ConfigError
from ulrzoo.models.pretrained import unseen_keys

__all__ = [
    "WeightSpec", "Located", "WeightNeed", "REGISTRY", "spec_for", "known_keys", "torch_hub_dir", "hf_hub_cache",
    "locate", "find_weight", "weight_settings", "resolve_weight_path", "needed_weights", "check_weights",
    "sha256_of", "main",
]

_TORCHVISION = "https://download.pytorch.org/models/"


@dataclass(frozen=True)
class WeightSpec:
    """One pretrained file (or folder) ulrzoo can use.

    ``files``: accepted names, the first is the canonical one; searched in ``weights_dir`` and torch hub's
    checkpoint cache. ``hf_repo``/``hf_files``: where it sits in the Hugging Face hub cache.
    ``folder``: a folder (a code clone) that must hold ``marker``; ``hub_repo_dir`` is torch hub's clone
    folder name for it. ``hash_in_name``: the canonical name ends in a sha256 prefix (torch hub convention).
    """

    key: str
    files: tuple[str, ...]
    what: str
    used_by: str
    source: str
    hf_repo: str | None = None
    hf_files: tuple[str, ...] = ()
    folder: bool = False
    marker: str | None = None
    hub_repo_dir: str | None = None
    sha256: str | None = None
    hash_in_name: bool = False

    @property
    def sha256_prefix(self) -> str | None:
        """The published sha256 (or its prefix from the canonical file name), None when unknown."""
        if self.sha256:
            return self.sha256
        if self.hash_in_name:
            match = re.search(r"-([a-f0-9]{6,})\.", self.files[0])
            return match.group(1) if match else None
        return None


def _torchvision(key: str, file: str, what: str, used_by: str) -> WeightSpec:
    return WeightSpec(key, (file,), what, used_by, _TORCHVISION + file, hash_in_name=True)


def _build_registry() -> dict[str, WeightSpec]:
    specs: list[WeightSpec] = []
    for depth, file in ((18, "resnet18-f37072fd.pth"), (34, "resnet34-b627a593.pth"), (50, "resnet50-0676ba61.pth"),
                        (101, "resnet101-63fe2227.pth"), (152, "resnet152-394f9c45.pth")):
        specs.append(_torchvision(f"resnet{depth}", file, f"torchvision ResNet-{depth} ImageNet (IMAGENET1K_V1)",
                                  f"seg=deeplab (seg.encoder_weights) when scale.resnet_depth={depth}"))
    for arch, file in (("vgg11", "vgg11-8a719046.pth"), ("vgg13", "vgg13-19584684.pth"),
                       ("vgg16", "vgg16-397923af.pth"), ("vgg19", "vgg19-dcbb9e9d.pth")):
        specs.append(_torchvision(arch, file, f"torchvision {arch.upper()} ImageNet (perceptual / feature loss)",
                                  f"afe=vgg (afe.weights) when scale.vgg.arch={arch}; the sr_pretrain stage"))
    specs.append(_torchvision(
        "alexnet", "alexnet-owt-7be5be79.pth",
        "torchvision AlexNet ImageNet: the LPIPS v0.1 backbone (its linear layers ship inside torchmetrics)",
        "metrics.lpips_weights (test metrics of every pipeline with an SR step)"))
    specs.append(WeightSpec(
        "fid_inception", ("weights-inception-2015-12-05-6726825d.pth", "pt_inception-2015-12-05-6726825d.pth"),
        "InceptionV3 (TF 2015-12-05) for FID, torch-fidelity's conversion (pytorch-fid's pt_inception file "
        "has the same layout)", "metrics.fid_weights (needs the torch-fidelity package)",
        "https://github.com/toshas/torch-fidelity/releases/download/v0.2.0/weights-inception-2015-12-05-6726825d.pth"))
    for variant, file in (("vit_b", "sam_vit_b_01ec64.pth"), ("vit_l", "sam_vit_l_0b3195.pth"),
                          ("vit_h", "sam_vit_h_4b8939.pth")):
        specs.append(WeightSpec(
            f"sam_{variant}", (file,), f"Segment Anything ViT-{variant[-1].upper()} checkpoint",
            f"seg=sam (seg.checkpoint) when scale.vit.variant={variant} with the variant's own sizes",
            "https://dl.fbaipublicfiles.com/segment_anything/" + file))
    for variant in ("tiny", "small", "base", "large"):
        name = variant.capitalize()
        specs.append(WeightSpec(
            f"dformer_{variant}", (f"DFormer_{name}.pth.tar",), f"DFormer-{name} ImageNet-pretrained RGB-D encoder",
            f"seg=dformer (seg.checkpoint) when scale.dformer.variant={variant} with the official depths",
            "the 'pretrained' ImageNet weights linked from https://github.com/VCIP-RGBD/DFormer (README)"))
    specs.append(WeightSpec(
        "radio_repo", ("RADIO",), "a local clone of NVlabs/RADIO (the torch hub code: hubconf.py)",
        "afe=radio / afe=agglomerative at scale=paper (afe.repo_dir)",
        "git clone https://github.com/NVlabs/RADIO (into weights_dir/RADIO)",
        folder=True, marker="hubconf.py", hub_repo_dir="NVlabs_RADIO_main"))
    for size in ("b", "l", "h", "g"):
        version = f"radio_v2.5-{size}"
        specs.append(WeightSpec(
            version, (f"{version}.pth.tar",), f"RADIOv2.5-{size.upper()} checkpoint (AM-RADIO, NVlabs)",
            f"afe.checkpoint when afe.version={version}" + (" (the paper's AFE, scale=paper)" if size == "g" else ""),
            f"https://huggingface.co/nvidia/RADIO/resolve/main/{version}.pth.tar",
            hf_repo="nvidia/RADIO", hf_files=(f"{version}.pth.tar",)))
    # timm's default pretrained tag for resnet10t is c3_in1k (timm.list_pretrained('resnet10t*'))
    specs.append(_timm_entry("resnet10t", "timm/resnet10t.c3_in1k", "resnet10t_176_c3-f3215ab1.pth"))
    return {spec.key: spec for spec in specs}


def _timm_spec(model_name: str) -> WeightSpec:
    """The spec of timm's default pretrained weights for ``model_name`` (``name`` or ``name.tag``), offline."""
    import timm

    cfg = timm.models.get_pretrained_cfg(model_name)
    if cfg is None:
        raise KeyError(f"timm has no pretrained weights for '{model_name}' (timm.list_pretrained('{model_name}*'))")
    legacy = cfg.url.rsplit("/", 1)[-1] if cfg.url else None
    return _timm_entry(model_name, cfg.hf_hub_id or f"timm/{model_name}", legacy)


def _timm_entry(model_name: str, hf_id: str, legacy_file: str | None) -> WeightSpec:
    tagged = hf_id.split("/")[-1]
    files = [f"{tagged}.safetensors", f"{tagged}.pth", f"{tagged}.bin"]
    if legacy_file:  # the older release file timm can also load (torch hub caches it under this name)
        files.append(legacy_file)
    return WeightSpec(
        f"timm_{model_name}", tuple(files), f"timm '{model_name}' ImageNet weights ({hf_id})",
        f"afe=timm (afe.weights) when afe.model_name={model_name}" + ("; the AFE of `ours` at scale=quick"
                                                                     if model_name == "resnet10t" else ""),
        f"https://huggingface.co/{hf_id} (model.safetensors; or timm.create_model('{model_name}', pretrained=True) "
        "on a machine with internet fills the Hugging Face cache)",
        hf_repo=hf_id, hf_files=("model.safetensors", "pytorch_model.bin"))


REGISTRY: dict[str, WeightSpec] = _build_registry()


def known_keys() -> list[str]:
    """The registry's keys (``timm_<model>`` works for any timm model with pretrained weights, too)."""
    return list(REGISTRY)


def spec_for(key: str) -> WeightSpec:
    """The spec of ``key``; a ``timm_<model>`` key outside the registry is built from timm's pretrained config."""
    if key in REGISTRY:
        return REGISTRY[key]
    if key.startswith("timm_"):
        try:
            return _timm_spec(key[len("timm_"):])
        except (KeyError, RuntimeError) as error:
            raise ConfigError(f"weights key '{key}': {error}") from error
    raise ConfigError(f"unknown weights key '{key}'; known: {', '.join(known_keys())}, or timm_<model name>")


# ------------------------------------------------------------------------------------------ caches
def _env_path(name: str) -> Path | None:
    value = os.environ.get(name)
    return Path(os.path.expanduser(value)) if value else None


def _xdg_cache() -> Path:
    return _env_path("XDG_CACHE_HOME") or Path.home() / ".cache"


def torch_hub_dir() -> Path:
    """torch hub's folder: ``$TORCH_HOME/hub`` (default ``$XDG_CACHE_HOME/torch`` or ~/.cache/torch)."""
    return (_env_path("TORCH_HOME") or _xdg_cache() / "torch") / "hub"


def hf_hub_cache() -> Path:
    """The Hugging Face hub cache: ``$HF_HUB_CACHE``, else ``$HF_HOME/hub``, else ~/.cache/huggingface/hub."""
    explicit = _env_path("HF_HUB_CACHE") or _env_path("HUGGINGFACE_HUB_CACHE")
    if explicit:
        return explicit
    return (_env_path("HF_HOME") or _xdg_cache() / "huggingface") / "hub"


def _hf_snapshots(repo_id: str) -> list[Path]:
    """Snapshot folders of ``repo_id`` in the HF cache: the one ``refs/main`` names first, then newest first."""
    repo = hf_hub_cache() / ("models--" + repo_id.replace("/", "--"))
    snapshots = repo / "snapshots"
    if not snapshots.is_dir():
        return []
    ordered: list[Path] = []
    ref = repo / "refs" / "main"
    if ref.is_file():
        main_snapshot = snapshots / ref.read_text().strip()
        if main_snapshot.is_dir():
            ordered.append(main_snapshot)
    others = sorted((p for p in snapshots.iterdir() if p.is_dir() and p not in ordered),
                    key=lambda p: p.stat().st_mtime, reverse=True)
    return ordered + others


@dataclass(frozen=True)
class Located:
    """A found file: its path and where it was found ("weights_dir", "torch hub cache", "Hugging Face cache")."""

    path: Path
    where: str


def _usable(spec: WeightSpec, path: Path) -> bool:
    if spec.folder:
        return path.is_dir() and (spec.marker is None or (path / spec.marker).is_file())
    return path.is_file()


def _candidates(spec: WeightSpec, weights_dir: Path, search_caches: bool) -> Iterable[Located]:
    """Every place ``spec`` may be, in search order (nothing is touched but the file system)."""
    for name in spec.files:
        yield Located(weights_dir / name, "weights_dir")
    if not search_caches:
        return
    hub = torch_hub_dir()
    if spec.hub_repo_dir:
        yield Located(hub / spec.hub_repo_dir, "torch hub cache")
    if not spec.folder:
        for name in spec.files:
            yield Located(hub / "checkpoints" / name, "torch hub cache")
    if spec.hf_repo:
        for snapshot in _hf_snapshots(spec.hf_repo):
            for name in spec.hf_files or spec.files:
                yield Located(snapshot / name, "Hugging Face cache")


def _default_weights_dir() -> Path:
    return Path(os.path.expanduser(os.environ.get("ULRZOO_WEIGHTS", "weights")))


def locate(key: str | WeightSpec, weights_dir: str | os.PathLike | None = None, *,
           search_caches: bool = True) -> Located | None:
    """Where the file of ``key`` is (first match in search order), or None; never downloads."""
    spec = key if isinstance(key, WeightSpec) else spec_for(key)
    folder = Path(os.path.expanduser(os.fspath(weights_dir))) if weights_dir is not None else _default_weights_dir()
    for found in _candidates(spec, folder, search_caches):
        if _usable(spec, found.path):
            return found
    return None


def find_weight(key: str, weights_dir: str | os.PathLike | None = None, *, search_caches: bool = True) -> Path | None:
    """The local path of pretrained file ``key``: ``weights_dir`` first, then torch hub / HF caches; None if absent.

    ``weights_dir`` defaults to ``$ULRZOO_WEIGHTS`` or ``./weights`` (the config's ``paths.weights_dir``).
    """
    found = locate(key, weights_dir, search_caches=search_caches)
    return found.path if found else None


# ------------------------------------------------------------------------------------------ config
def weight_settings(cfg: DictConfig) -> tuple[Path, bool, bool]:
    """(weights dir, search caches, allow random) from the ``weights:`` block, with safe defaults."""
    def pick(key: str, default):
        value = OmegaConf.select(cfg, key, default=default, throw_on_missing=False)
        return default if value is None else value

    folder = pick("weights.dir", None) or pick("paths.weights_dir", None)
    folder_path = Path(os.path.expanduser(str(folder))) if folder else _default_weights_dir()
    return folder_path, bool(pick("weights.search_caches", True)), bool(pick("weights.allow_random", True))


def _no_key(key) -> bool:
    return key is None or str(key).strip().lower() in ("", "none", "null")


def resolve_weight_path(key: str | None, root: DictConfig) -> str | None:
    """The ``${ulrzoo_weight:KEY}`` resolver: the found path, else None (``check_weights`` reports or refuses)."""
    if _no_key(key):
        return None
    weights_dir, search_caches, _ = weight_settings(root)
    found = locate(spec_for(str(key)), weights_dir, search_caches=search_caches)
    return str(found.path) if found is not None else None


@dataclass
class WeightNeed:
    """One pretrained file a config asks for. ``key`` None: no published file fits (random init by design)."""

    config_key: str
    key: str | None
    spec: WeightSpec | None = None
    found: Located | None = None
    context: str = ""   # "" for the run itself, else e.g. "stage sr_pretrain"

    @property
    def missing(self) -> bool:
        return self.key is not None and self.found is None


_CALL = re.compile(r"^\$\{ulrzoo_weight:(.*)\}$", re.S)


def _weight_refs(node: DictConfig, out: dict[str, str]) -> None:
    """Collect ``full key -> raw value`` of every value that is exactly ``${ulrzoo_weight:...}`` under ``node``.

    Node links (``afe: ${scale.agglomerative}``) are followed; the full key is where the value really lives.
    """
    raw = OmegaConf.to_container(node, resolve=False)
    for key, value in raw.items():
        if isinstance(value, str) and _CALL.match(value.strip()):
            out[node._get_full_key(key)] = value.strip()
        elif isinstance(value, dict) or (isinstance(value, str) and OmegaConf.is_interpolation(node, key)):
            child = node[key]  # a linked node (e.g. afe: ${scale.agglomerative}) resolves to its target
            if isinstance(child, DictConfig):
                _weight_refs(child, out)


def _used_parts(cfg: DictConfig) -> list[str]:
    """The config parts this run builds: the segmenter, the feature extractor, the image metrics."""
    p = cfg.pipeline
    parts = []
    if not OmegaConf.is_missing(cfg, "seg") and p.seg_from != "none":
        parts.append("seg")
    loss_weights = {k: float(v) for k, v in (p.get("weights") or {}).items()}
    if cfg.get("afe") is not None and (loss_weights.get("fea") or loss_weights.get("percep")):
        parts.append("afe")
    if cfg.get("metrics") is not None and p.sr_from != "identity":
        parts.append("metrics")
    return parts


def needed_weights(cfg: DictConfig, context: str = "") -> list[WeightNeed]:
    """Every pretrained file ``cfg``'s run builds from, found or not (nothing raised for missing files)."""
    refs: dict[str, str] = {}
    for part in _used_parts(cfg):
        _weight_refs(cfg[part], refs)
    # Evaluate each key expression in place, on a copy whose resolver returns the key itself.
    probe = copy.deepcopy(cfg)
    OmegaConf.set_readonly(probe, False)
    weights_dir, search_caches, _ = weight_settings(cfg)
    needs = []
    for full_key, raw in refs.items():
        OmegaConf.update(probe, full_key, raw.replace("${ulrzoo_weight:", "${ulrzoo_weight_key:", 1), merge=False)
        key = OmegaConf.select(probe, full_key)
        if _no_key(key):
            needs.append(WeightNeed(full_key, None, context=context))
            continue
        spec = spec_for(str(key))
        needs.append(WeightNeed(full_key, spec.key, spec, locate(spec, weights_dir, search_caches=search_caches),
                                context))
    return needs


def _put_at(spec: WeightSpec, weights_dir: Path) -> str:
    target = weights_dir / spec.files[0]
    return f"{target}/ (a folder holding {spec.marker})" if spec.folder else str(target)


def _missing_lines(missing: list[WeightNeed], weights_dir: Path) -> list[str]:
    lines = []
    for need in missing:
        spec = need.spec
        where = f" for {need.context}" if need.context else ""
        lines.append(f"  - {spec.key} ({need.config_key}{where}): {spec.what}. Put it at {_put_at(spec, weights_dir)}"
                     f"; get it from {spec.source}")
    return lines


def check_weights(cfg: DictConfig) -> list[WeightNeed]:
    """Check that every pretrained file the run needs is here, before anything trains.

    Missing files with ``weights.allow_random=false`` (the paper scale): one ConfigError listing them all
    with how to obtain each. With ``weights.allow_random=true`` (the quick scale): one warning listing the
    files not yet reported in this process. Either way the resolver gave the models None for those files,
    so the models themselves stay quiet. Returns the needs.
    """
    needs = needed_weights(cfg)
    missing = [n for n in needs if n.missing]
    if not missing:
        return needs
    weights_dir, search_caches, allow_random = weight_settings(cfg)
    searched = f"{weights_dir}" + (" and the torch hub / Hugging Face caches" if search_caches else "")
    if not allow_random:
        raise ConfigError("\n".join(
            [f"{len(missing)} pretrained file(s) missing (looked in {searched}):", *_missing_lines(missing, weights_dir),
             "Put them there (paths.weights_dir / $ULRZOO_WEIGHTS), or set weights.allow_random=true to start "
             "those parts from random weights. List them with: python -m ulrzoo.weights <the run's overrides>"]))
    new = set(unseen_keys(("ulrzoo.weights", n.key) for n in missing))
    fresh = [n for n in missing if ("ulrzoo.weights", n.key) in new]
    if fresh:
        warnings.warn("\n".join(
            [f"{len(fresh)} pretrained file(s) not found (looked in {searched}); these parts start from RANDOM "
             "weights (weights.allow_random=true):", *_missing_lines(fresh, weights_dir)]), UserWarning, stacklevel=3)
    return needs


# ------------------------------------------------------------------------------------------ CLI
def sha256_of(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """sha256 hex digest of a file, read in chunks (weights can be gigabytes)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(chunk), b""):
            digest.update(block)
    return digest.hexdigest()


def _describe_found(spec: WeightSpec, found: Located, hashing: bool) -> list[str]:
    lines = [f"    found at:  {found.path}  ({found.where})"]
    if spec.folder:
        return lines + [f"    folder with {spec.marker}"]
    size = found.path.stat().st_size
    lines.append(f"    size:      {size} bytes ({size / 2**20:.1f} MiB)")
    if hashing:
        digest = sha256_of(found.path)
        expected = spec.sha256_prefix if found.path.name == spec.files[0] else spec.sha256
        verdict = ""
        if expected:
            verdict = ("  (matches the published sha256 prefix)" if digest.startswith(expected)
                       else f"  WARNING: the published sha256 starts with {expected}: corrupt or another version?")
        lines.append(f"    sha256:    {digest}{verdict}")
    return lines


def _describe(need: WeightNeed, weights_dir: Path, allow_random: bool, hashing: bool) -> list[str]:
    where = f"  [{need.context}]" if need.context else ""
    if need.key is None:
        return [f"[n/a]     {need.config_key}{where}: not applicable: random init by design "
                "(no published file fits the configured architecture)"]
    spec = need.spec
    status = "found" if need.found else ("missing" if allow_random else "MISSING")
    lines = [f"[{status}]".ljust(10) + f"{spec.key}  <- {need.config_key}{where}",
             f"    what:      {spec.what}", f"    expected:  {' or '.join(spec.files)}"]
    if need.found:
        lines += _describe_found(spec, need.found, hashing)
    else:
        lines.append(f"    put it at: {_put_at(spec, weights_dir)}")
        lines.append(f"    get it:    {spec.source}")
        if allow_random:
            lines.append("    (weights.allow_random=true: that part starts from random weights)")
    return lines


def _stage_needs(cfg: DictConfig, overrides: list[str]) -> list[WeightNeed]:
    """The files of the stages this run takes parts from (needed unless the stage is already cached)."""
    from ulrzoo.config import compose
    from ulrzoo.stages import STAGE_FOR_PART, stage_overrides

    needs = []
    for part, stage in STAGE_FOR_PART.items():
        if cfg.pipeline.get(f"{part}_from") == "stage":
            stage_cfg = compose(stage_overrides(overrides, stage))
            needs += needed_weights(stage_cfg, context=f"stage {stage}, unless cached")
    return needs


def _unique(needs: list[WeightNeed]) -> list[WeightNeed]:
    seen, out = set(), []
    for need in needs:
        ident = (need.key, need.config_key) if need.key is None else need.key
        if ident not in seen:
            seen.add(ident)
            out.append(need)
    return out


def _list_all(overrides: list[str], hashing: bool) -> int:
    from ulrzoo.config import compose

    weights_dir, search_caches, _ = weight_settings(compose(overrides))
    print(f"ulrzoo pretrained files (weights_dir={weights_dir}, search_caches={str(search_caches).lower()})")
    for spec in REGISTRY.values():
        need = WeightNeed("", spec.key, spec, locate(spec, weights_dir, search_caches=search_caches))
        lines = _describe(need, weights_dir, True, hashing)
        lines[0] = f"[{'found' if need.found else 'missing'}]".ljust(10) + spec.key
        lines.insert(2, f"    used by:   {spec.used_by}")
        print("\n".join(lines))
    print("timm_<model> keys work for any timm model with pretrained weights (Hugging Face cache layout).")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m ulrzoo.weights [--all] [--no-hash] [overrides...]``; returns the exit code."""
    from ulrzoo.config import check_choices, compose

    args = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in args):
        print(__doc__)
        print("usage: python -m ulrzoo.weights [--all] [--no-hash] +pipeline=P +seg=S [overrides...]")
        return 0
    hashing = "--no-hash" not in args
    show_all = "--all" in args
    overrides = [a for a in args if a not in ("--all", "--no-hash")]
    try:
        if show_all:
            return _list_all(overrides, hashing)
        cfg = compose(overrides)
        check_choices(cfg)
        needs = _unique(needed_weights(cfg) + _stage_needs(cfg, overrides))
    except (ConfigError, HydraException, OmegaConfBaseException) as error:
        print(f"config error: {error}", file=sys.stderr)
        return 2
    weights_dir, search_caches, allow_random = weight_settings(cfg)
    print(f"pretrained files for: {' '.join(overrides) or '(defaults)'}")
    print(f"  weights_dir={weights_dir}  search_caches={str(search_caches).lower()}  "
          f"allow_random={str(allow_random).lower()}")
    for need in needs:
        print("\n".join(_describe(need, weights_dir, allow_random, hashing)))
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
