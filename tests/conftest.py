"""Shared test settings: a tiny scale that runs every code path in seconds, with no dashboards.

Fixtures (request them by name; no test imports this file):
- `tiny`: the function tiny(tmp_path, batch_size=2) -> the overrides of a few-second run.
- `tiny_cfg`: the function tiny_cfg(pipeline, seg, tmp_path, *extra, batch_size=2) -> (cfg, overrides).
- `tiny_overrides`: tiny(tmp_path) for the test's own tmp_path.
Both functions are session-scoped fixtures, so module-scoped fixtures (a shared real run built from
`tmp_path_factory`) can request them too. Constants for parametrize come from the package itself
(`ulrzoo.config.plan.PIPELINES`, `ulrzoo.config.compose.choices("seg")`); import-time helpers live in tests/helpers/.

Disk: a module's real runs (module-scoped fixtures from `tmp_path_factory`) write checkpoints of tens of MB
each; they are deleted when the module is done, unless one of its tests failed (pytest keeps a failed
function-scoped tmp_path too: `tmp_path_retention_policy = "failed"` in pyproject.toml).

Markers: `slow` (deselected by default, see pyproject.toml) and `gpu` (skipped here when
torch.cuda.is_available() is false). The suite runs on two pytest-xdist workers, a test file per worker
(`-n 2 --dist loadfile` in pyproject.toml: module-scoped runs stay in one process); `-n 0` runs in one.
"""

from __future__ import annotations

import logging
import os
import shutil

import pytest

os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("WANDB_SILENT", "true")
if os.environ.get("PYTEST_XDIST_WORKER"):  # the two pytest-xdist workers share the cores: one thread each
    os.environ.setdefault("OMP_NUM_THREADS", "1")

from ulrzoo.config.validation import compose  # noqa: E402  (after the wandb settings above)


def _tiny(tmp_path, batch_size: int = 2) -> list[str]:
    """Overrides for a few-second run: 32 px HR, 8+4+4 images, 2 steps per epoch, no wandb."""
    return [
        "scale.hr=32", "scale.sr_in=8", f"scale.batch_size={batch_size}",
        "scale.epochs.hr_seg=1", "scale.epochs.sr_pretrain=1", "scale.epochs.joint=1",
        "scale.limit_train_batches=2", "data.splits.train=8", "data.splits.val=4", "data.splits.test=4",
        "scale.rrdb.num_block=1", "scale.rrdb.num_feat=8", "scale.rrdb.growth=8",
        "disc.base_channels=8", "disc.num_layers=2",
        "logger.wandb.enabled=false", "trainer.enable_progress_bar=false",
        f"paths.cache_dir={tmp_path}/cache", f"paths.output_dir={tmp_path}/out",
        f"paths.weights_dir={tmp_path}/weights", "weights.search_caches=false",  # the developer's caches stay out
    ]


def _tiny_cfg(pipeline: str, seg: str, tmp_path, *extra: str, batch_size: int = 2):
    """(composed config, its overrides) of `pipeline` x `seg` at the tiny scale, plus `extra` overrides."""
    over = [f"+pipeline={pipeline}", f"+seg={seg}"] + _tiny(tmp_path, batch_size) + list(extra)
    # disc.* overrides need a discriminator in the config; pipelines without one drop them
    cfg = compose([o for o in over if not o.startswith("disc.")])
    if cfg.get("disc") is not None:
        cfg = compose(over)
    return cfg, over


@pytest.fixture(autouse=True)
def _no_log_handler_on_a_closed_stream():
    """Hydra, run in-process by a test (`ulrzoo train --help` under capsys), configures the root logger with a
    handler on the sys.stdout of that moment: capsys's stream, closed when the test ends. Every later message
    through root then prints "--- Logging error ---" into the next test's captured stderr. Such a handler can
    never write again, so it is dropped before each test (a CLI process runs Hydra once and never sees this)."""
    for logger in [logging.getLogger(), *logging.Logger.manager.loggerDict.values()]:
        for handler in getattr(logger, "handlers", [])[:]:
            if isinstance(handler, logging.StreamHandler) and getattr(handler.stream, "closed", False):
                logger.removeHandler(handler)


@pytest.fixture(scope="session", name="tiny")
def tiny_fixture():
    return _tiny


@pytest.fixture(scope="session", name="tiny_cfg")
def tiny_cfg_fixture():
    return _tiny_cfg


@pytest.fixture
def tiny_overrides(tmp_path):
    return _tiny(tmp_path)


def pytest_collection_modifyitems(config, items):
    """Skip @pytest.mark.gpu tests on machines without CUDA (they stay collected, so counts match)."""
    gpu_items = [item for item in items if item.get_closest_marker("gpu") is not None]
    if not gpu_items:
        return  # no torch import or CUDA probe when no GPU test was selected
    import torch

    if torch.cuda.is_available():
        return
    skip = pytest.mark.skip(reason="needs a CUDA device: torch.cuda.is_available() is false here")
    for item in gpu_items:
        item.add_marker(skip)


_FAILED_MODULES: set[str] = set()   # modules with a failed test: their files stay for debugging


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    if report.failed:
        _FAILED_MODULES.add(item.nodeid.split("::")[0])
    return report


@pytest.fixture(scope="module", autouse=True)
def _delete_module_files_when_done(request, tmp_path_factory):
    """What this module's tests and fixtures wrote under the session's tmp folder goes once the module is done:
    the suite's real runs would otherwise pile up to several GB on a small CI disk. Autouse, so it is set up
    before (and torn down after) every other module-scoped fixture."""
    base = tmp_path_factory.getbasetemp()
    before = set(base.iterdir())
    yield
    if request.node.nodeid not in _FAILED_MODULES:
        for path in set(base.iterdir()) - before:
            shutil.rmtree(path, ignore_errors=True)


def pytest_terminal_summary(terminalreporter):
    """The documented-commands test's time table (a user property, so it comes back from an xdist worker too)."""
    from helpers.doc_commands import TIME_TABLE

    for report in terminalreporter.stats.get("passed", []) + terminalreporter.stats.get("failed", []):
        for name, value in getattr(report, "user_properties", []):
            if name == TIME_TABLE:
                terminalreporter.write_sep("=", "documented commands, wall time each")
                terminalreporter.write_line(value)
