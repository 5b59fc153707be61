"""Rerun telemetry for every service: the one place that decides where the data goes (hub, file, off).

All services of a run log into one recording: they share `MF_RUN_ID` as the recording id and connect to the
hub the launcher starts (`MF_RERUN_URL`), or each saves its own .rrd (`MF_RERUN_SAVE`) to merge later.
Telemetry is never allowed to stop a service: sink errors are reported once and the stream goes quiet.

A recording is chunks; each chunk carries its own schema (~1.8 kB), so a chunk per logged row made the
demo's recording 66 MB, mostly schema (32,000 chunks for 8 MB of data); batched it is 8 MB (2,700
chunks, the same rows; `mirrorfield demo` on the 2-core machine). Two things keep rows together:
series (joint transforms, scalars, points, camera images and their overlays, verdicts) are buffered per
entity and sent as columns (`series`, `rr.send_columns`) once they span `SPAN` s of sim time, so a chunk's
size follows the content, not the machine's load; what is logged row by row (bar charts, events) is
merged by the SDK's batcher every `BATCH_TICK` s. A series that gets no row for `IDLE` s, or whose oldest
row has waited `MAX_WAIT` s, is sent by a flusher thread: the live viewer lags by at most that.
Every process that opens the recording also sends the viewer layout (services/telemetry/blueprint.py), so
whichever comes first, `demo`, `up` + `experiment` or a lone service, the viewer gets the same layout.

    MF_RERUN       hub | file | off       (default: hub when MF_RERUN_URL is set, else off)
    MF_RERUN_URL   rerun+http://127.0.0.1:9876/proxy
    MF_RERUN_SAVE  path of the .rrd for mode "file"
    MF_RUN_ID      recording id shared by every process of one run
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

APP_ID = "mirrorfield"
TIMELINE = "sim"

SPAN = 2.0  # s of sim time one chunk of a series covers: the demo's recording is then ~2,700 chunks, 8 MB,
# whatever the load (a 1 s wall-time rule gave 3,200 chunks on a quiet machine and 9,000, 22 MB, at load 20)
IDLE = 1.0  # s of wall time without a new row before a series' rows are sent (its last rows arrive)
MAX_WAIT = 5.0  # s of wall time a row may wait at most: the live view's lag on a slow (e.g. paced) stream
BATCH_TICK = 2.0  # s of wall time between the SDK batcher's flushes (row-by-row logs: bar charts, events)
MAX_ROWS = 1000  # rows of one series per chunk at most (bounds a chunk's size and the memory held)

log = logging.getLogger(__name__)


@dataclass
class _Series:
    """Rows of one entity waiting to be sent as columns: sim times, values, and how values become columns."""

    columns: Callable[[list], Iterable[Any]]
    times: list[float] = field(default_factory=list)
    values: list = field(default_factory=list)
    since: float = 0.0  # wall (monotonic) time of the oldest waiting row
    last: float = 0.0  # ... and of the newest


@dataclass(frozen=True)
class TelemetryConfig:
    mode: str = "off"  # hub | file | off
    url: str | None = None
    save_path: str | None = None
    run_id: str = "mirrorfield"

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> "TelemetryConfig":
        env = os.environ if env is None else env
        url = env.get("MF_RERUN_URL") or None
        mode = env.get("MF_RERUN") or ("hub" if url else "off")
        if mode not in ("hub", "file", "off"):
            raise ValueError(f"MF_RERUN: expected hub, file or off, got {mode!r}")
        save = env.get("MF_RERUN_SAVE") or None
        if mode == "hub" and not url:
            raise ValueError("MF_RERUN=hub needs MF_RERUN_URL")
        if mode == "file" and not save:
            raise ValueError("MF_RERUN=file needs MF_RERUN_SAVE")
        return cls(mode=mode, url=url, save_path=save, run_id=env.get("MF_RUN_ID") or "mirrorfield")


class Telemetry:
    """A thin wrapper over one `rerun.RecordingStream`; every method is a no-op when telemetry is off."""

    def __init__(self, config: TelemetryConfig, service: str):
        self.config = config
        self.service = service
        self._rec = None
        if config.mode == "off":
            return
        import rerun as rr  # imported lazily: services with telemetry off never pay for it

        self._rr = rr
        self._series: dict[str, _Series] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        batcher = rr.ChunkBatcherConfig(flush_tick=BATCH_TICK, flush_num_rows=MAX_ROWS)
        rec = rr.RecordingStream(APP_ID, recording_id=config.run_id, send_properties=False, batcher_config=batcher)
        if config.mode == "hub":
            rec.connect_grpc(config.url)
        else:
            rec.save(config.save_path)
        self._rec = rec
        from services.telemetry import blueprint

        self.send_blueprint(blueprint.build())
        self._flusher = threading.Thread(target=self._flush_loop, name=f"telemetry-{service}", daemon=True)
        self._flusher.start()

    @classmethod
    def from_env(cls, service: str) -> "Telemetry":
        """The telemetry of `service` as the environment configures it (what every service's main uses)."""
        return cls(TelemetryConfig.from_env(), service)

    def __enter__(self) -> "Telemetry":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def enabled(self) -> bool:
        return self._rec is not None

    @property
    def rr(self):
        """The rerun module, for building archetypes (only valid when enabled)."""
        return self._rr

    def log(self, path: str, entity: Any, *, t: float | None = None, static: bool = False) -> None:
        """Log one archetype at sim time `t` (s); `static` for geometry that never changes."""
        if self._rec is None:
            return
        try:
            if t is not None and not static:
                self._rec.set_time(TIMELINE, duration=float(t))
            self._rec.log(path, entity, static=static)
        except Exception as exc:  # noqa: BLE001 - telemetry must never take a service down
            log.warning("telemetry %s: logging %s failed (%s); telemetry off from now on", self.service, path, exc)
            self._rec = None

    def series(self, path: str, value: Any, columns: Callable[[list], Iterable[Any]], *, t: float) -> None:
        """Append one row (`value` at sim time `t`, s) to the series at `path`; `columns(values)` turns the
        waiting values into the component columns of `rr.send_columns` (the same function for a path)."""
        if self._rec is None:
            return
        with self._lock:
            s = self._series.get(path)
            if s is None:
                s = self._series[path] = _Series(columns)
            now = time.monotonic()
            if not s.values:
                s.since = now
            s.last = now
            s.times.append(float(t))
            s.values.append(value)
            full = len(s.values) >= MAX_ROWS or abs(s.times[-1] - s.times[0]) >= SPAN
        if full:
            self.flush_series(path)

    def flush_series(self, *paths: str) -> None:
        """Send the waiting rows of `paths` (all series when none is named) as one chunk each."""
        if self._rec is None:
            return
        with self._lock:
            names = paths or tuple(self._series)
            batches = []
            for name in names:
                s = self._series.get(name)
                if s is not None and s.values:
                    batches.append((name, s.columns, s.times, s.values))
                    s.times, s.values = [], []
        rec = self._rec
        for name, columns, times, values in batches:
            if rec is None:
                return
            try:
                rec.send_columns(name, indexes=[self._rr.TimeColumn(TIMELINE, duration=times)],
                                 columns=columns(values))
            except Exception as exc:  # noqa: BLE001 - telemetry must never take a service down
                log.warning("telemetry %s: sending %s failed (%s); telemetry off from now on", self.service, name, exc)
                self._rec = None

    def _flush_loop(self) -> None:
        """Send every series idle for `IDLE` s or waiting `MAX_WAIT` s (so an idle service's last rows arrive)."""
        while not self._stop.wait(IDLE / 4):
            now = time.monotonic()
            with self._lock:
                due = [n for n, s in self._series.items()
                       if s.values and (now - s.last >= IDLE or now - s.since >= MAX_WAIT)]
            if due:
                self.flush_series(*due)

    def scalar(self, path: str, value: float, *, t: float) -> None:
        if self._rec is not None:
            self.series(path, float(value), _scalars(self._rr), t=t)

    def event(self, path: str, text: str, *, t: float) -> None:
        if self._rec is not None:
            self.log(path, self._rr.TextLog(text), t=t)

    def send_blueprint(self, blueprint: Any) -> None:
        if self._rec is not None:
            try:
                self._rec.send_blueprint(blueprint)
            except Exception as exc:  # noqa: BLE001
                log.warning("telemetry %s: blueprint not sent (%s)", self.service, exc)

    def close(self) -> None:
        """Send what waits, flush and disconnect; idempotent."""
        stop = getattr(self, "_stop", None)  # absent when telemetry is off
        if stop is not None and not stop.is_set():
            stop.set()
            self._flusher.join(timeout=5.0)
            self.flush_series()
        rec, self._rec = self._rec, None
        if rec is not None:
            try:
                rec.flush()
                rec.disconnect()
            except Exception:  # noqa: BLE001
                pass


def _scalars(rr):
    return lambda values: rr.Scalars.columns(scalars=values)
