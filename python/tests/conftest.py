"""Shared fixtures: the repository paths and the `nearmiss` binary (for cross-checks)."""

from __future__ import annotations

import os
import pathlib
import shutil

import pytest

import nearmiss

REPO = pathlib.Path(__file__).resolve().parents[2]


def nearmiss_binary() -> str | None:
    """The `nearmiss` CLI: $NEARMISS_BIN, target/release/nearmiss, or one on PATH."""
    env = os.environ.get("NEARMISS_BIN")
    if env:
        return env
    built = REPO / "target" / "release" / "nearmiss"
    if built.exists():
        return str(built)
    return shutil.which("nearmiss")


@pytest.fixture(scope="session")
def nearmiss_bin() -> str:
    """Path to the CLI; the cross-checks that need it skip without it (CI always has it)."""
    b = nearmiss_binary()
    if b is None:
        if os.environ.get("CI"):
            pytest.fail("CI must build the nearmiss binary before the Python tests")
        pytest.skip("the nearmiss binary is not built (cargo build --release)")
    return b


@pytest.fixture(params=nearmiss.SCENARIOS)
def scenario_name(request: pytest.FixtureRequest) -> str:
    """Every built-in scenario."""
    return request.param
