"""The layers of paper Fig. 2, their populations and sites, and the stacked state layout (one row per field).

Grip and transport are separate sub-fields (STS_G/STS_T, F5_G/F5_T): alternatives inhibit each other only
within a category, so F5 can hold one grip and one transport at once. PF holds the four chains (combinations
of one grip and one transport); PFC is parameterised by target height; CUE holds the object colours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cognition.errors import InputError
from cognition.params import ModelParams

GRIPS = ("PG", "FG")
TRANSPORTS = ("AT", "BT")
CHAINS = ("PG-AT", "FG-BT", "PG-BT", "FG-AT")
FIELDS = ("STS_G", "STS_T", "PF", "F5_G", "F5_T", "PFC", "CUE")


def chain_parts(chain: str) -> tuple[str, str]:
    """'PG-AT' -> ('PG', 'AT')."""
    grip, transport = chain.split("-")
    return grip, transport


def gaussian(n: int, centre: float, sigma: float) -> np.ndarray:
    """exp(-(x - centre)^2 / 2 sigma^2) over sites x = 0 .. n-1 (unit height)."""
    x = np.arange(n, dtype=float)
    return np.exp(-((x - centre) ** 2) / (2.0 * sigma**2))


@dataclass(frozen=True)
class Layout:
    """Where everything lives: field rows of the stacked state, population centres in sites."""

    n: int
    pfc_heights: tuple[float, float]
    colours: tuple[str, ...]

    @classmethod
    def from_params(cls, p: ModelParams) -> "Layout":
        if p.n_sites < 16:
            raise InputError(f"n_sites must be at least 16, got {p.n_sites}")
        lo, hi = p.pfc_heights
        if not hi > lo:
            raise InputError(f"pfc_heights must increase, got {p.pfc_heights}")
        return cls(n=int(p.n_sites), pfc_heights=(float(lo), float(hi)), colours=tuple(p.colours))

    def row(self, field: str) -> int:
        """The row of `field` in the stacked (len(FIELDS), n) state."""
        try:
            return FIELDS.index(field)
        except ValueError:
            raise InputError(f"unknown field {field!r}; known: {FIELDS}") from None

    def populations(self, field: str) -> tuple[str, ...]:
        """The labelled populations of a field (PFC has none: it is a height axis)."""
        return {"STS_G": GRIPS, "F5_G": GRIPS, "STS_T": TRANSPORTS, "F5_T": TRANSPORTS,
                "PF": CHAINS, "CUE": self.colours, "PFC": ()}[FIELDS[self.row(field)]]

    def centre(self, field: str, population: str) -> float:
        """The site at the centre of a population: populations share the field evenly."""
        pops = self.populations(field)
        if population not in pops:
            raise InputError(f"unknown population {population!r} in {field}; known: {pops}")
        return (pops.index(population) + 0.5) * self.n / len(pops)

    def height_to_site(self, height_m: float) -> float:
        """PFC site (fractional) of a target height in metres; InputError outside pfc_heights."""
        lo, hi = self.pfc_heights
        if not lo <= float(height_m) <= hi:
            raise InputError(f"goal height {height_m} m outside the PFC range {self.pfc_heights} m")
        return (float(height_m) - lo) / (hi - lo) * (self.n - 1)

    def site_to_height(self, site: float) -> float:
        lo, hi = self.pfc_heights
        return lo + float(site) / (self.n - 1) * (hi - lo)
