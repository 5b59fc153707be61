"""The real stack for the hardening suites (fuzz, flood): every service of deploy/compose.yaml in its own
process through the launcher (services/commands/demo.py's stack_env / up / down), once for the package,
with a client bus on a background event loop (`Probe`) so hypothesis tests stay plain functions."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from services.commands import demo
from tests.hardening.probe import Probe

SERVICES = ("twin", "camera", "tracking", "cognition", "planner", "trial")


@pytest.fixture(scope="package")
def stack(tmp_path_factory):
    run_dir = Path(tmp_path_factory.mktemp("hardening")) / "run"
    run_dir.mkdir()
    # 320 x 240: nothing here needs vision to see the markers, and the twin renders 4x faster
    env = demo.stack_env(run_dir, paced=False, base={**os.environ, "MF_TWIN_SIZE": "320x240"})
    saved = dict(os.environ)
    os.environ.update(env)
    try:
        demo.up(run_dir, env, only=("router", "rerun", *SERVICES))
        yield {"run_dir": run_dir, "env": env}
    finally:
        demo.down(env)
        os.environ.clear()
        os.environ.update(saved)


@pytest.fixture(scope="package")
def probe(stack):
    with Probe() as p:
        p.wait_alive(set(SERVICES), 60.0)
        yield p
