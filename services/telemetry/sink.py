"""Rerun telemetry for every service: the one place that decides where the data goes (hub, file, off).

All services of a run log into one recording: they share `MF_RUN_ID` as the recording id and connect to the
hub the launcher starts (`MF_RERUN_URL`), or each saves its own .rrd (`MF_RERUN_SAVE`) to merge later.
Telemetry is never allowed to stop a service: sink errors are reported once and the stream goes quiet.

    MF_RERUN       hub | file | off       (default: hub when MF_RERUN_URL is set, else off)
    MF_RERUN_URL   rerun+http://127.0.0.1:9876/proxy
    MF_RERUN_SAVE  path of the .rrd for mode "file"
    MF_RUN_ID      recording id shared by every process of one run
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

APP_ID = "mirrorfield"
TIMELINE = "sim"

log = logging.getLogger(__name__)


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
        rec = rr.RecordingStream(APP_ID, recording_id=config.run_id, send_properties=False)
        if config.mode == "hub":
            rec.connect_grpc(config.url)
        else:
            rec.save(config.save_path)
        self._rec = rec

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

    def scalar(self, path: str, value: float, *, t: float) -> None:
        if self._rec is not None:
            self.log(path, self._rr.Scalars([float(value)]), t=t)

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
        """Flush and disconnect; idempotent."""
        rec, self._rec = self._rec, None
        if rec is not None:
            try:
                rec.flush()
                rec.disconnect()
            except Exception:  # noqa: BLE001
                pass
