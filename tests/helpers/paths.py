"""Fixed places the tests read from, independent of how deep a test file sits under tests/."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]          # tests/helpers/paths.py -> the repository root
TEST_FIXTURES = REPO / "tests" / "fixtures"          # small committed reference files (e.g. DFormer key tables)
SHARED = REPO.parent / "shared"                      # ../shared beside the repository (not committed here)
