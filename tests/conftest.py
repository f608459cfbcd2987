"""Suite-wide strictness and shared fixtures.

Strictness follows STYLE.md: rank promotion raises, warnings are errors (pyproject), and float64 is
available (the reference-compatible AIF mode needs it; float32 tests ask for it explicitly).
"""

import json
import os
from pathlib import Path

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

SHARED_DIR = (Path(__file__).resolve().parents[1].parent / "shared").resolve()
REFERENCE_DIR = SHARED_DIR / "reference"
RESCO_DIR = SHARED_DIR / "resco"
RESCO_MAPS = ("cologne1", "cologne3", "cologne8", "ingolstadt1", "ingolstadt7", "ingolstadt21",
              "grid4x4", "arterial4x4")  # fmt: skip


def _shared(path: Path) -> Path:
    """A folder of `../shared`: fails (not skips) under CI when the data is missing."""
    if not path.is_dir():
        message = f"shared data not found at {path}"
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(message + " (CI=true: the shared data is required)")
        pytest.skip(message)
    return path


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """`../shared/reference`: the published implementation's data."""
    return _shared(REFERENCE_DIR)


@pytest.fixture(scope="session")
def resco_dir() -> Path:
    """`../shared/resco`: RESCO's maps and signal table."""
    return _shared(RESCO_DIR)


@pytest.fixture(scope="session")
def resco_table(resco_dir) -> dict:
    """RESCO's signal table (`resco_signals.json`)."""
    return json.loads((resco_dir / "resco_signals.json").read_text())
