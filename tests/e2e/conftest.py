"""The whole stack as separate processes (services/commands/demo.py's launcher path, with the trial service
a campaign drives), once for the e2e module.

Unpaced twin bounded by tracking's frame acks, free local ports, a fresh run directory (logs, the Rerun
recording, cognition's links) under pytest's tmp dir; the stack is taken down after the module.
"""

import os
from pathlib import Path

import pytest

from services.commands import demo


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    run_dir = Path(tmp_path_factory.mktemp("e2e")) / "run"
    run_dir.mkdir()
    env = demo.stack_env(run_dir, paced=False)
    saved = dict(os.environ)
    os.environ.update(env)  # this process is a client of the stack's router, in its recording
    try:
        demo.up(run_dir, env, only=(*demo.STACK, "trial"))  # trial: the campaign's cell service
        yield {"run_dir": run_dir, "env": env}
    finally:
        demo.down(env)
        os.environ.clear()
        os.environ.update(saved)
