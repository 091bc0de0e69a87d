"""Shared fixtures: the built-in vehicle and the shared data folder (../shared beside the repo);
the ``slow`` mark and larger time bounds of the end-to-end tests."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tiltquad_px4.model.vehicle import Vehicle, load_vehicle

pytest_plugins = ("pytester",)

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
SHARED_CANDIDATES = (REPO.parent / "shared", REPO.parent.parent / "shared")
SHARED_MISSING = "shared data folder missing"

#: end-to-end modules (PX4 stand-in over real sockets, the demo) and their time bound, s
SLOW_MODULES = {"test_bridge_sitl_run": 600, "test_bridge_sitl_legacy": 600,
                "test_bridge_standin": 300, "test_sim_demo": 900}
#: single end-to-end tests elsewhere (long closed-loop simulations), their time bound, s
SLOW_TESTS = {"test_model_aided::test_closed_loop_estimation_scenario_against_truth": 300,
              "test_sim::test_mixer_in_the_loop_hovers_and_steps": 300,
              "test_sim::test_unfavourable_start_meets_the_thesis_figures": 300}


def in_ci() -> bool:
    """Whether the tests run in CI (``CI=true``, as GitHub Actions and GitLab set it)."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


@pytest.fixture(scope="session")
def aliv3() -> Vehicle:
    return load_vehicle("aliv3")


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The project's shared/ folder (logs, reference files), a sibling of the repository.

    Missing, the tests that need it are skipped with a banner at the end of the run; with
    ``CI=true`` they fail, so that CI never passes without the real logs."""
    for cand in SHARED_CANDIDATES:
        if (cand / "data").is_dir():
            return cand
    msg = (f"{SHARED_MISSING}: this test needs the real logs and reference files in shared/ "
           f"(looked for {' and '.join(str(c / 'data') for c in SHARED_CANDIDATES)})")
    if in_ci():
        pytest.fail(msg + "; CI=true, so this is a failure, not a skip", pytrace=False)
    pytest.skip(msg)


def pytest_collection_modifyitems(config, items) -> None:
    """Mark the end-to-end tests ``slow`` and give them their larger time bound."""
    for item in items:
        module = item.module.__name__.rpartition(".")[2] if item.module else ""
        bound = SLOW_MODULES.get(module) or SLOW_TESTS.get(f"{module}::{item.originalname}")
        if bound:
            item.add_marker(pytest.mark.slow)
            if item.get_closest_marker("timeout") is None:
                item.add_marker(pytest.mark.timeout(bound))


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    """Say loudly, at the end, how many tests did not run for want of the shared data."""
    skipped = [r for r in terminalreporter.stats.get("skipped", [])
               if SHARED_MISSING in str(getattr(r, "longrepr", ""))]
    if skipped:
        terminalreporter.write_sep("!", f"{len(skipped)} tests did NOT run: {SHARED_MISSING} "
                                        f"(see the skip reasons above; CI=true makes them fail)",
                                   red=True, bold=True)
