"""The scene description: a scenario turned into named boxes in the world frame.

Pure numpy (no SAPIEN). This is the geometry the twin builds its bodies from. The planner does not read
it: it plans on what tracking perceived (planner/workspace.py); `workspace_of` gives the planner the
scenario's truth instead, for tests and for the full-knowledge oracle (what a robot that knew the world
exactly could do). The table is the robot cell's fixed furniture, defined once in planner/workspace.py
(the robot knows the table it is bolted to as it knows its own kinematics) and built here from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner import workspace as ws
from twin.scenario import Scenario

TABLE_TOP = ws.TABLE_TOP
TABLE_THICKNESS = ws.TABLE_THICKNESS
TABLE_EXTENT = ws.TABLE_EXTENT  # x range, y range (m)
PAD_THICKNESS = 0.004  # a target of height 0 is a thin coloured pad on the table


@dataclass(frozen=True)
class Box:
    """An axis-aligned box: `center` and `half_size` in metres, world frame."""

    name: str
    kind: str  # table | pillar | bar | target | object
    center: tuple[float, float, float]
    half_size: tuple[float, float, float]

    @property
    def lower(self) -> np.ndarray:
        return np.subtract(self.center, self.half_size)

    @property
    def upper(self) -> np.ndarray:
        return np.add(self.center, self.half_size)


def _box(name: str, kind: str, lo: tuple[float, float, float], hi: tuple[float, float, float]) -> Box:
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    return Box(name, kind, tuple((lo_a + hi_a) / 2), tuple((hi_a - lo_a) / 2))


def table(scenario: Scenario) -> Box:
    (x0, x1), (y0, y1) = TABLE_EXTENT
    return _box("table", "table", (x0, y0, TABLE_TOP - TABLE_THICKNESS), (x1, y1, TABLE_TOP))


def bridge(scenario: Scenario, bar: bool | None = None) -> list[Box]:
    """Pillars and, when present, the bar (a deck `depth` deep along x, underside at `bar_height`).

    `bar` overrides `scenario.bridge.bar` (the human may see the bar removed while the robot does not).
    """
    b = scenario.bridge
    bar = b.bar if bar is None else bar
    bx, by = b.position
    x0, x1 = bx - b.depth / 2, bx + b.depth / 2
    top = b.bar_height + b.thickness
    half = b.span / 2
    boxes = [
        _box("pillar_left", "pillar", (x0, by + half, 0.0), (x1, by + half + b.pillar_width, top)),
        _box("pillar_right", "pillar", (x0, by - half - b.pillar_width, 0.0), (x1, by - half, top)),
    ]
    if bar:
        boxes.append(_box("bar", "bar", (x0, by - half, b.bar_height), (x1, by + half, top)))
    return boxes


def targets(scenario: Scenario) -> list[Box]:
    boxes = []
    for name, t in scenario.targets.items():
        (tx, ty), (sx, sy) = t.position, t.size
        height = max(t.height, PAD_THICKNESS)
        boxes.append(_box(f"target_{name}", "target", (tx - sx / 2, ty - sy / 2, 0.0), (tx + sx / 2, ty + sy / 2, height)))
    return boxes


def object_box(scenario: Scenario, at: str | None = None) -> Box:
    """The object at its start position, or resting on target `at`."""
    sx, sy, sz = scenario.object.size
    if at is None:
        (x, y), base = scenario.object.position, 0.0
    else:
        (x, y), base = scenario.targets[at].position, surface_height(scenario, at)
    return _box("object", "object", (x - sx / 2, y - sy / 2, base), (x + sx / 2, y + sy / 2, base + sz))


def surface_height(scenario: Scenario, target: str) -> float:
    """Height of a target's top surface, where a placed object's bottom rests (m)."""
    return max(scenario.targets[target].height, PAD_THICKNESS)


def place_position(scenario: Scenario, target: str) -> np.ndarray:
    """Where the object's centre is once placed at `target` (m, world frame)."""
    (x, y) = scenario.targets[target].position
    return np.array([x, y, surface_height(scenario, target) + scenario.object.size[2] / 2])


def object_start(scenario: Scenario) -> np.ndarray:
    """The object's centre at the start of a trial (m, world frame)."""
    x, y = scenario.object.position
    return np.array([x, y, scenario.object.size[2] / 2])


def obstacles(scenario: Scenario, bar: bool | None = None) -> list[Box]:
    """Every fixed box a moving arm, hand or carried object may collide with."""
    return [table(scenario), *bridge(scenario, bar), *targets(scenario)]


def workspace_of(scenario: Scenario, bar: bool | None = None, margins: ws.Margins = ws.EXACT) -> ws.Workspace:
    """The planner's Workspace with the scenario's true geometry (no perception error: no margins by
    default). Not the trial path's: there the planner gets tracking's estimate (services/nodes/planner.py)."""
    b = scenario.bridge
    present = b.bar if bar is None else bar
    pillars = {}
    for box in bridge(scenario, bar=False):
        side = box.name.removeprefix("pillar_")
        pillars[side] = (float(box.lower[0]), float(box.lower[1]), float(box.upper[0]), float(box.upper[1]))
    (bx, _), top = b.position, b.bar_height + b.thickness
    targets = {name: ws.Target(tuple(t.position), surface_height(scenario, name), tuple(t.size))
               for name, t in scenario.targets.items()}
    return ws.Workspace(object_position=tuple(scenario.object.position), object_size=tuple(scenario.object.size),
                        bridge=ws.Bridge((bx - b.depth / 2, bx + b.depth / 2), pillars, b.bar_height, top, present),
                        targets=targets, margins=margins)
