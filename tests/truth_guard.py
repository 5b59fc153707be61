"""Test helper: a tripwire on the scenario's truth (issue 11).

`no_truth(monkeypatch)` makes every way to the scenario's truth fail loudly while it is active: the
scenario loaders and `default()` (twin.scenario) and every public function of twin.layout (the boxes the
twin builds its world from), in those modules and wherever a module under test bound them by name
(`from twin.scenario import default`). Reading them raises TruthRead naming what was read, so a test
that runs tracking, the planner or the via-point imitator inside it proves none of them reads the truth.
`Judged(scenario)` stands in for a trial record's scenario: the demonstrated goal (the judge's) only.
"""

from __future__ import annotations

import inspect
import sys

from twin import layout
from twin import scenario as scn

LOADERS = ("default", "load", "loads", "from_dict")


class TruthRead(AssertionError):
    """Something read the scenario's truth where only perception may be used."""


def _trap(name: str):
    def tripped(*args, **kwargs):
        raise TruthRead(f"the scenario's truth was read: {name}()")
    return tripped


def no_truth(monkeypatch, packages: tuple[str, ...] = ("services", "planner", "cognition", "bus")) -> list[str]:
    """Arm the tripwire (undone with `monkeypatch`); returns what was trapped."""
    real = {getattr(scn, n): f"twin.scenario.{n}" for n in LOADERS}
    real |= {f: f"twin.layout.{n}" for n, f in vars(layout).items()
             if inspect.isfunction(f) and f.__module__ == layout.__name__ and not n.startswith("_")}
    trapped = []
    for mod in (scn, layout):
        for n, f in list(vars(mod).items()):
            if inspect.isfunction(f) and f in real:
                monkeypatch.setattr(mod, n, _trap(real[f]))
                trapped.append(real[f])
    for name, mod in list(sys.modules.items()):
        if mod is None or not name.startswith(packages):
            continue
        for n, f in list(vars(mod).items()):
            if inspect.isfunction(f) and f in real:
                monkeypatch.setattr(mod, n, _trap(f"{real[f]} (bound in {name})"))
                trapped.append(f"{name}.{n}")
    return trapped


class Judged:
    """A trial record's scenario as the judge sees it: the demonstration (its goal), nothing else."""

    def __init__(self, scenario):
        object.__setattr__(self, "_s", scenario)

    def __getattr__(self, name):
        if name == "demonstration":
            return object.__getattribute__(self, "_s").demonstration
        raise TruthRead(f"the scenario's truth was read: scenario.{name}")
