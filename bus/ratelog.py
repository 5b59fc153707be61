"""Warnings about what peers send, rate-limited with bounded memory (bad payloads, failed handlers, drops).

A peer chooses the key (under a wildcard) and the source name, so neither may grow memory or the log:
`RateLimitedLog.warn(topic, text)` logs `text` unless the same `topic` was logged within the last
`quiet_s` seconds or the log's token bucket (`burst` lines, refilled at `per_s`) is empty; suppressed
lines are counted and the next line that gets through says how many were suppressed. It remembers at
most `max_topics` recent topics (least recently logged forgotten first). `BoundedCounter` counts per
name for at most `max_names` names; the rest are counted under one overflow name.

Log lines use the wall clock (time.monotonic), never a decision: they do not affect determinism.
"""

from __future__ import annotations

import collections
import logging
import time
from collections.abc import Callable, Hashable

OVERFLOW = "(other keys)"


class RateLimitedLog:
    """Warnings through `logger`, at most `burst` at once and `per_s` per second on average, each topic at
    most once per `quiet_s`."""

    def __init__(self, logger: logging.Logger, *, burst: int = 10, per_s: float = 0.2, quiet_s: float = 60.0,
                 max_topics: int = 256, clock: Callable[[], float] = time.monotonic) -> None:
        self.logger = logger
        self.burst, self.per_s, self.quiet_s, self.max_topics = burst, per_s, quiet_s, max_topics
        self.suppressed = 0  # lines not logged since the last one that was
        self.suppressed_total = 0
        self._clock = clock
        self._tokens = float(burst)
        self._refilled = clock()
        self._recent: collections.OrderedDict[Hashable, float] = collections.OrderedDict()

    def warn(self, topic: Hashable, msg: str, *args: object) -> bool:
        """Log `msg % args` as a warning unless rate-limited; True if it was logged."""
        now = self._clock()
        self._tokens = min(self.burst, self._tokens + (now - self._refilled) * self.per_s)
        self._refilled = now
        last = self._recent.get(topic)
        if (last is not None and now - last < self.quiet_s) or self._tokens < 1.0:
            self.suppressed += 1
            self.suppressed_total += 1
            return False
        self._tokens -= 1.0
        self._recent[topic] = now
        self._recent.move_to_end(topic)
        while len(self._recent) > self.max_topics:
            self._recent.popitem(last=False)
        if self.suppressed:
            msg = f"{msg} ({self.suppressed} similar warnings suppressed before this one)"
            self.suppressed = 0
        self.logger.warning(msg, *args)
        return True


class BoundedCounter(collections.Counter):
    """A Counter of at most `max_names` names; further names are counted under OVERFLOW."""

    def __init__(self, max_names: int = 1024) -> None:
        super().__init__()
        self.max_names = max_names

    def add(self, name: str, n: int = 1) -> None:
        if name not in self and len(self) >= self.max_names:
            name = OVERFLOW
        self[name] += n
