"""deploy.launcher.proc.wait_exit: a service's exit is noticed even when asyncio's child watcher misses it."""

import asyncio
import subprocess
import sys
import time
from types import SimpleNamespace

from deploy.launcher.proc import STATUS_LOST, ZOMBIE_GRACE_S, wait_exit


def test_an_exit_nobody_reaps_is_noticed_from_the_zombie_and_its_code_kept():
    # a child with no watcher waiting for it (Popen does not reap until asked): it stays a zombie
    child = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"])
    unwatched = SimpleNamespace(pid=child.pid, returncode=None)
    began = time.monotonic()
    code = asyncio.run(wait_exit(unwatched, timeout=30.0))
    assert code == 3
    assert time.monotonic() - began < ZOMBIE_GRACE_S + 10.0  # noticed after the grace, not at the timeout


def test_a_running_process_is_waited_for_until_the_timeout():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        assert asyncio.run(wait_exit(SimpleNamespace(pid=child.pid, returncode=None), timeout=2.0)) is None
    finally:
        child.kill()
        child.wait()


def test_a_process_reaped_without_its_returncode_reaching_the_loop_is_noticed_as_lost():
    # reaped by someone else (here Popen.wait; in the failure, asyncio's watcher thread) while the asyncio
    # Process never got its returncode: the launcher must not wait for ever
    child = subprocess.Popen([sys.executable, "-c", "raise SystemExit(0)"])
    child.wait()
    began = time.monotonic()
    code = asyncio.run(wait_exit(SimpleNamespace(pid=child.pid, returncode=None), timeout=30.0))
    assert code == STATUS_LOST
    assert time.monotonic() - began < ZOMBIE_GRACE_S + 10.0  # after the grace, not at the timeout
