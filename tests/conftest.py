"""Suite-wide strictness and shared fixtures.

Strictness follows STYLE.md: rank promotion raises, warnings are errors (pyproject), and float64 is
available (the reference-compatible AIF mode needs it; float32 tests ask for it explicitly).
"""

import os
from pathlib import Path

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

REFERENCE_DIR = (Path(__file__).resolve().parents[1].parent / "shared" / "reference").resolve()


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """`../shared/reference`: fails (not skips) under CI when the data is missing."""
    if not REFERENCE_DIR.is_dir():
        message = f"reference data not found at {REFERENCE_DIR}"
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(message + " (CI=true: reference data is required)")
        pytest.skip(message)
    return REFERENCE_DIR
