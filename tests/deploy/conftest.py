"""Fixtures of the launcher tests (helpers in launcher_helpers.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.deploy.launcher_helpers import isolated_env


@pytest.fixture
def env(tmp_path: Path) -> dict[str, str]:
    """An isolated environment for one test stack: own ports, cell and state directory."""
    return isolated_env(tmp_path)
