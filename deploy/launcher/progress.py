"""What `up -d` prints while it waits: each service once, as it becomes ready (started and healthy, or
finished with exit 0), with the seconds since `up` began, read from the state file the launcher rewrites."""

from __future__ import annotations

from typing import Any


def service_ready(svc: dict[str, Any]) -> bool:
    """A state-file service entry that counts as up (deploy/launcher/proc.py ServiceRunner.ready)."""
    if svc.get("state") == "exited":
        return svc.get("exit_code") == 0
    return svc.get("state") == "running" and svc.get("healthy") is not False


class Announcer:
    """Lines for the services of a state that became ready since the last call (each service once)."""

    def __init__(self) -> None:
        self.shown: set[str] = set()

    def lines(self, state: dict[str, Any] | None, elapsed: float) -> list[str]:
        if not state:
            return []
        selected = state.get("selected", [])
        out = []
        for name in selected:
            svc = state.get("services", {}).get(name)
            if name in self.shown or svc is None or not service_ready(svc):
                continue
            self.shown.add(name)
            how = "healthy" if svc.get("healthy") else ("done" if svc.get("state") == "exited" else "started")
            out.append(f"  {name:<10} {how:<8} {elapsed:5.1f} s   ({len(self.shown)}/{len(selected)})")
        return out
