"""The decision readout: which population of each category holds a self-sustained peak, and since when.

A population counts as decided once the maximum activation of its field crosses u_TH = 0 at a site nearest
to that population (the threshold for a self-sustained pattern, paper section 3.2); the recorded time is
the model time of that crossing. A field whose maximum falls back below u_TH is undecided again.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cognition.layout import Layout
from cognition.params import U_TH

CATEGORY_FIELDS = {"goal": "PFC", "grip": "F5_G", "transport": "F5_T", "chain": "PF",
                   "seen_grip": "STS_G", "seen_transport": "STS_T", "cue": "CUE"}


@dataclass(frozen=True)
class Decision:
    """What the fields decided: labels (None where no peak) and the model time (s) each peak formed."""

    goal: str | None = None
    grip: str | None = None
    transport: str | None = None
    chain: str | None = None
    t_goal: float | None = None
    t_grip: float | None = None
    t_transport: float | None = None
    t_chain: float | None = None

    @property
    def complete(self) -> bool:
        """F5 holds one grip and one transport, and PFC one goal."""
        return None not in (self.goal, self.grip, self.transport)

    @property
    def t_decision(self) -> float | None:
        """When the last of goal, grip and transport became a peak."""
        return max(self.t_goal, self.t_grip, self.t_transport) if self.complete else None

    def shifted(self, offset: float) -> "Decision":
        """The same decision with every time moved by `offset` seconds (e.g. to a trial's start)."""
        def sh(t):
            return None if t is None else round(t + offset, 9)
        return Decision(self.goal, self.grip, self.transport, self.chain, sh(self.t_goal), sh(self.t_grip),
                        sh(self.t_transport), sh(self.t_chain))

    def as_dict(self) -> dict:
        return {"goal": self.goal, "grip": self.grip, "transport": self.transport, "chain": self.chain,
                "t_goal": self.t_goal, "t_grip": self.t_grip, "t_transport": self.t_transport,
                "t_chain": self.t_chain, "t_decision": self.t_decision}


class Readout:
    """Labels and times of the current peaks; the model calls `update` when a field crosses u_TH."""

    def __init__(self, layout: Layout, goal_labeller: Callable[[float], str | None]):
        self.layout = layout
        self._goal_labeller = goal_labeller
        self.labels: dict[str, str | None] = {c: None for c in CATEGORY_FIELDS}
        self.times: dict[str, float | None] = {c: None for c in CATEGORY_FIELDS}
        self._rows = {c: layout.row(f) for c, f in CATEGORY_FIELDS.items()}

    def reset(self) -> None:
        self.labels = {c: None for c in CATEGORY_FIELDS}
        self.times = {c: None for c in CATEGORY_FIELDS}

    def label_at(self, field: str, site: float) -> str | None:
        if field == "PFC":
            return self._goal_labeller(site)
        pops = self.layout.populations(field)
        centres = [self.layout.centre(field, p) for p in pops]
        return pops[int(np.argmin([abs(site - c) for c in centres]))]

    def update(self, u: np.ndarray, t: float) -> None:
        """Re-read every category from u (fields, n) at model time t; keeps the time of unchanged peaks."""
        peaks = u.max(axis=1) > U_TH
        for cat, row in self._rows.items():
            if peaks[row]:
                label = self.label_at(CATEGORY_FIELDS[cat], float(np.argmax(u[row])))
                if label != self.labels[cat]:
                    self.labels[cat], self.times[cat] = label, t
            else:
                self.labels[cat], self.times[cat] = None, None

    def decision(self) -> Decision:
        lab, tim = self.labels, self.times
        return Decision(goal=lab["goal"], grip=lab["grip"], transport=lab["transport"], chain=lab["chain"],
                        t_goal=tim["goal"], t_grip=tim["grip"], t_transport=tim["transport"],
                        t_chain=tim["chain"])
