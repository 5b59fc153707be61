"""The decision readout: which population of each category holds a self-sustained peak, and since when.

A population counts as decided once its activation (the maximum within 2 sites of its centre; a goal's
site in PFC) crosses u_TH = 0, the threshold for a self-sustained pattern (paper section 3.2); the recorded
time is the model time of that crossing. A category is decided while exactly one of its populations is
above u_TH: with none, or with two (an ambiguous state, listed in `ambiguous`), its label is None.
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
    ambiguous: tuple[str, ...] = ()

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
                        sh(self.t_transport), sh(self.t_chain), self.ambiguous)

    def as_dict(self) -> dict:
        return {"goal": self.goal, "grip": self.grip, "transport": self.transport, "chain": self.chain,
                "t_goal": self.t_goal, "t_grip": self.t_grip, "t_transport": self.t_transport,
                "t_chain": self.t_chain, "t_decision": self.t_decision, "ambiguous": list(self.ambiguous)}


class Readout:
    """Labels and times of the current peaks; the model calls `update` when some site block crosses u_TH."""

    HALF_WIDTH = 2  # sites either side of a population's centre

    def __init__(self, layout: Layout, goal_sites: Callable[[], dict[str, float]]):
        self.layout = layout
        self._goal_sites = goal_sites
        self._rows = {c: layout.row(f) for c, f in CATEGORY_FIELDS.items()}
        self._centres = {f: {p: layout.centre(f, p) for p in layout.populations(f)}
                         for f in CATEGORY_FIELDS.values() if f != "PFC"}
        self.reset()

    def reset(self) -> None:
        self.labels: dict[str, str | None] = {c: None for c in CATEGORY_FIELDS}
        self.times: dict[str, float | None] = {c: None for c in CATEGORY_FIELDS}
        self.ambiguous: set[str] = set()

    def above(self, field: str, row: np.ndarray) -> list[str]:
        """The populations of `field` whose activation in `row` exceeds u_TH."""
        sites = self._goal_sites() if field == "PFC" else self._centres[field]
        w = self.HALF_WIDTH
        return [p for p, c in sites.items() if row[max(0, int(round(c)) - w): int(round(c)) + w + 1].max() > U_TH]

    def update(self, u: np.ndarray, t: float) -> None:
        """Re-read every category from u (fields, n) at model time t; keeps the time of unchanged peaks."""
        for cat, row in self._rows.items():
            pops = self.above(CATEGORY_FIELDS[cat], u[row])
            label = pops[0] if len(pops) == 1 else None
            if len(pops) > 1:
                self.ambiguous.add(cat)
            else:
                self.ambiguous.discard(cat)
            if label != self.labels[cat]:
                self.labels[cat], self.times[cat] = label, (t if label is not None else None)

    def decision(self) -> Decision:
        lab, tim = self.labels, self.times
        amb = tuple(c for c in ("goal", "chain", "grip", "transport") if c in self.ambiguous)
        return Decision(goal=lab["goal"], grip=lab["grip"], transport=lab["transport"], chain=lab["chain"],
                        t_goal=tim["goal"], t_grip=tim["grip"], t_transport=tim["transport"],
                        t_chain=tim["chain"], ambiguous=amb)
