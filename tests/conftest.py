"""Shared pytest fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` (real sequences, photos, homographies); skips the test if absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {SHARED_DATA}")
    return SHARED_DATA


@pytest.fixture(scope="session")
def shared_sequences(shared_data: Path) -> Path:
    """``../shared/data/sequences``; skips the test if absent."""
    p = shared_data / "sequences"
    if not p.is_dir():
        pytest.skip(f"shared sequences not found at {p}")
    return p
