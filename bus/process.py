"""Running a service process: `python -m services.x` ends with `sys.exit(run(main))`.

`run(main)` runs the coroutine function `main` under asyncio (on uvloop where installed: its cross-thread
wake-up, which every zenoh callback uses, is cheaper; MF_EVENT_LOOP=asyncio picks the standard loop) and
turns SIGTERM and SIGINT into cancellation of its task, so `async with open_bus(...)` blocks unwind and every resource closes (the
health token is withdrawn before the process exits). Inside `main`, `await forever()` waits for that.
"""

from __future__ import annotations

import asyncio
import logging
import os
import signal
from collections.abc import Awaitable, Callable
from typing import Any

log = logging.getLogger(__name__)


async def forever() -> None:
    """Wait until the task is cancelled (by SIGTERM/SIGINT under `run`)."""
    await asyncio.Event().wait()


async def _supervise(main: Callable[[], Awaitable[Any]]) -> int:
    loop = asyncio.get_running_loop()
    task = asyncio.current_task()
    stopped: list[int] = []

    def stop(signum: int) -> None:
        stopped.append(signum)
        task.cancel()

    for signum in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(signum, stop, signum)
    try:
        result = await main()
    except asyncio.CancelledError:
        if not stopped:
            raise
        log.info("pid %d stopped by %s", os.getpid(), signal.Signals(stopped[0]).name)
        return 0
    finally:
        for signum in (signal.SIGTERM, signal.SIGINT):
            loop.remove_signal_handler(signum)
    return int(result or 0)


def loop_factory(choice: str | None = None) -> Callable[[], asyncio.AbstractEventLoop] | None:
    """The event loop factory for `choice` ("uvloop", "asyncio"; default MF_EVENT_LOOP, else uvloop if
    installed); None means asyncio's default loop."""
    choice = (choice or os.environ.get("MF_EVENT_LOOP", "") or "uvloop").lower()
    if choice == "asyncio":
        return None
    try:
        import uvloop
    except ImportError:
        return None
    return uvloop.new_event_loop


def run(main: Callable[[], Awaitable[Any]]) -> int:
    """Run `main()` until it returns or a SIGTERM/SIGINT arrives; the exit status (0 on a signal)."""
    logging.basicConfig(level=os.environ.get("MF_LOG_LEVEL", "INFO"),
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    with asyncio.Runner(loop_factory=loop_factory()) as runner:
        return runner.run(_supervise(main))
