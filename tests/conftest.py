"""Shared fixtures: the built-in vehicle and the shared data folder (../shared beside the repo)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tiltquad_px4.model.vehicle import Vehicle, load_vehicle

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="session")
def aliv3() -> Vehicle:
    return load_vehicle("aliv3")


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The project's shared/ folder (logs, reference files), a sibling of the repository."""
    for cand in (REPO.parent / "shared", REPO.parent.parent / "shared"):
        if (cand / "data").is_dir():
            return cand
    pytest.skip("shared/ folder not found beside the repository")
