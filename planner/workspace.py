"""The planner's own description of the workspace: what it plans around, as perception reported it.

The planner never reads a scenario file (issue 11): the trial hands it tracking's Scene estimate, which
services/nodes/planner.py turns into a `Workspace`; tests and the full-knowledge oracle build one from a
scenario with twin.layout.workspace_of. A Workspace holds the object (start centre x, y and size), the
bridge (deck along x, the pillars' footprints, the bar's underside and top, whether the bar is there),
the targets (footprint centre and size, surface height) and the safety margin the planner keeps to
the perceived furniture.

The table is not perceived: it is the robot cell's fixed furniture (the robot is bolted to it at the
origin, table top z = 0 defines the world frame), known to the robot as its own kinematics are. Its box
lives here (TABLE_*), and twin/layout.py builds the twin's table from these numbers, so there is one
definition and the planner needs nothing from twin/.

Margins (why these numbers): tracking's scene estimate was measured against the truth over 24
perturbed worlds (`python -m services.bench.scene_error --worlds 24 --seed 1`: 640 x 480, the rig
calibrated from the twin's checkerboard at 0.21 px; the module's docstring has the run) and over the
campaign's worlds 0-29 of seed 1 (docs/campaign/README.md), with each marker's point fitted to its
silhouettes (services.vision.scene.fit_marker). Worst errors over both: deck front/back (x) 1.07 mm, bar
underside/top (z) 1.65 mm, pillar inner faces (y) 2.28 mm, target footprint centres (x, y) 4.3 mm,
target surfaces (z) 4.4 mm (p95 of all furniture coordinates 2.3 mm; with blob centroids they were 1.7,
2.1, 4.6, 6.8 and 6.8 mm).
The planner already keeps ROBOT_MARGIN (5 mm, planner/collision.py) to every face for the PD drives'
tracking error; the perception error is independent of it, so the clearance kept to a perceived face
is the root sum of squares of the two, sqrt(ROBOT_MARGIN^2 + e^2), with e the worst measured error of
that coordinate rounded up to the next half millimetre: each face moves out by that minus ROBOT_MARGIN
(PERCEPTION_MARGINS: deck 0.2 mm, bar 0.4 mm, pillars 0.6 mm, targets 1.7 mm). Why not the plain sum
(7 mm under the bar): FG + BT to the default low target has only 1.5-2 mm to spare between forearm
and bar beyond ROBOT_MARGIN on the perceived default scene, so summed worst cases would make the paper's
infer-goal act impossible although both allowances are worst cases that do not coincide. The target
surfaces are not raised: the object is put down on them (a surface seen too high is a drop of a few
mm, too low a push the object's -2 mm margin and the PD drives absorb); the table is not perceived at
all. Whether the bar is there (Bridge.bar) is perceived: tracking tells the bar's top face from what
lies behind it (services.vision.scene.bar_present), in the robot's bridge, seen before the act. The
object's size is measured from its silhouettes (services.vision.scene.fit_box, within 1 mm on the
rendered worlds), so the object's box needs no margin of its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from planner.errors import PlannerInputError

TABLE_TOP = 0.0
TABLE_THICKNESS = 0.04
TABLE_EXTENT = ((-0.35, 1.05), (-0.60, 0.60))  # x range, y range (m): the cell's table, robot base at 0


@dataclass(frozen=True)
class Margins:
    """How far (m) the planner moves each perceived face out: the deck's front and back (x), the bar's
    underside and top (z), the pillars' faces (y), the targets' footprint edges (x, y)."""

    deck_x: float = 0.0
    bar_z: float = 0.0
    pillar_y: float = 0.0
    target_xy: float = 0.0

    def __post_init__(self) -> None:
        for name in ("deck_x", "bar_z", "pillar_y", "target_xy"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 0.05):
                raise PlannerInputError(f"margins.{name}: {v!r} m is outside [0, 0.05] m")


EXACT = Margins()  # the truth (tests, the full-knowledge oracle)
ROBOT_MARGIN = 0.005  # = planner.collision.ROBOT_MARGIN (collision imports this module, not the reverse)
SCENE_ERRORS = {"deck_x": 0.0015, "bar_z": 0.002, "pillar_y": 0.0025, "target_xy": 0.0045}  # worst, rounded up


def beyond_robot_margin(error: float) -> float:
    """How far (m) to move a perceived face out so the clearance to it is sqrt(ROBOT_MARGIN^2 + error^2)."""
    return float(np.hypot(ROBOT_MARGIN, error) - ROBOT_MARGIN)


PERCEPTION_MARGINS = Margins(**{k: beyond_robot_margin(e) for k, e in SCENE_ERRORS.items()})  # docstring


@dataclass(frozen=True)
class Box:
    """An axis-aligned obstacle box: lower and upper corners (m, world frame), a name and a kind
    (table | pillar | bar | target | object)."""

    name: str
    kind: str
    lower: tuple[float, float, float]
    upper: tuple[float, float, float]

    def grown(self, x: float, y: float, z: float, top: bool = True) -> "Box":
        """The box grown by x, y, z m on each side along each axis (its top too unless `top` is False)."""
        lo = np.subtract(self.lower, [x, y, z])
        hi = np.add(self.upper, [x, y, z if top else 0.0])
        return Box(self.name, self.kind, tuple(lo.tolist()), tuple(hi.tolist()))


@dataclass(frozen=True)
class Target:
    """A place target: footprint centre (x, y) and size (sx, sy), surface height above the table (m)."""

    position: tuple[float, float]
    height: float
    size: tuple[float, float]

    @property
    def surface(self) -> float:
        """Where a placed object's bottom rests: the perceived height, never below the table top. The
        table is the cell's own furniture, known exactly; a thin pad on it seen a few mm too low (stereo
        depth error, up to 4.4 mm measured) is on the table, not under it. Without this a pad seen below
        z = 0 made an inverted target box that the held object 'hit' at every place posture (campaign
        seed 1 worlds 19 and 52: no FG place posture on the perceived scene, one on the true one)."""
        return max(float(self.height), TABLE_TOP)


@dataclass(frozen=True)
class Bridge:
    """The bridge: the deck from x0 to x1 (m), pillar footprints (x0, y0, x1, y1) keyed left (+y) and
    right, the bar's underside `bar_height` and its top `bar_top` (m), and whether the bar is there."""

    deck: tuple[float, float]
    pillars: dict[str, tuple[float, float, float, float]]
    bar_height: float
    bar_top: float
    bar: bool = True

    @property
    def span(self) -> tuple[float, float]:
        """The y range between the pillars' inner faces (m)."""
        return self.pillars["right"][3], self.pillars["left"][1]


@dataclass(frozen=True)
class Workspace:
    """Everything the planner plans around, with the margins it keeps to the perceived furniture."""

    object_position: tuple[float, float]
    object_size: tuple[float, float, float]
    bridge: Bridge
    targets: dict[str, Target] = field(default_factory=dict)
    margins: Margins = PERCEPTION_MARGINS
    others: tuple[Box, ...] = ()  # the other objects of a sequence where they rest (planner/chain.py)

    def __post_init__(self) -> None:
        check(self)

    def with_bar(self, present: bool | None) -> "Workspace":
        return self if present is None else replace(self, bridge=replace(self.bridge, bar=bool(present)))

    def object_start(self) -> np.ndarray:
        """The object's centre where it stands (m)."""
        return np.array([*self.object_position, TABLE_TOP + self.object_size[2] / 2])

    def place_position(self, goal: str) -> np.ndarray:
        """Where the object's centre is once placed on target `goal` (m)."""
        t = self.targets[goal]
        return np.array([*t.position, t.surface + self.object_size[2] / 2])

    def place_positions(self, goal: str) -> list[np.ndarray]:
        """Where the object's centre may be put down on `goal`, best first: the footprint's centre, then
        moved along x and y by the slack the footprint leaves with the object wholly on it and the
        margin kept (a target 10 cm square, a 5 cm object, the 3.6 mm margin: 2.1 cm), then into the
        footprint's corners (both at once: the slack is the same along each axis). Why: right behind
        the deck or under it the centre may leave the hand no room, a point 1-2 cm off often does; a
        target both deep under the deck and near a pillar needs the point moved away from both."""
        centre = self.place_position(goal)
        t = self.targets[goal]
        dx_, dy_ = ((t.size[i] - self.object_size[i]) / 2 - self.margins.target_xy for i in (0, 1))
        d = min(dx_, dy_)
        if d < 0.002:
            return [centre]
        sides = ((-d, 0), (d, 0), (0, -d), (0, d))
        corners = ((-d, -d), (-d, d), (d, -d), (d, d))
        return [centre, *(centre + np.array([dx, dy, 0.0]) for dx, dy in (*sides, *corners))]

    def object_box(self, at: str | None = None) -> Box:
        """The object standing at its start, or resting on target `at`."""
        c = self.object_start() if at is None else self.place_position(at)
        half = np.asarray(self.object_size) / 2
        return Box("object", "object", tuple((c - half).tolist()), tuple((c + half).tolist()))

    def obstacles(self) -> list[Box]:
        """The table, the pillars, the bar when it is there, the targets; furniture grown by the margins;
        the other objects of a sequence (`others`, as given)."""
        out = [table_box()]
        b, m = self.bridge, self.margins
        for side, (px0, py0, px1, py1) in sorted(b.pillars.items()):
            box = Box(f"pillar_{side}", "pillar", (px0, py0, TABLE_TOP), (px1, py1, b.bar_top))
            out.append(box.grown(m.deck_x, m.pillar_y, m.bar_z))
        if b.bar:
            ry, ly = b.span
            box = Box("bar", "bar", (b.deck[0], ry, b.bar_height), (b.deck[1], ly, b.bar_top))
            out.append(box.grown(m.deck_x, m.pillar_y, m.bar_z))
        for name, t in sorted(self.targets.items()):
            if t.surface <= TABLE_TOP:
                continue  # a mark on the table top: the table's own box is the obstacle there
            (tx, ty), (sx, sy) = t.position, t.size
            box = Box(f"target_{name}", "target", (tx - sx / 2, ty - sy / 2, TABLE_TOP), (tx + sx / 2, ty + sy / 2, t.surface))
            out.append(box.grown(m.target_xy, m.target_xy, 0.0, top=False))
        return out + list(self.others)


def table_box() -> Box:
    (x0, x1), (y0, y1) = TABLE_EXTENT
    return Box("table", "table", (x0, y0, TABLE_TOP - TABLE_THICKNESS), (x1, y1, TABLE_TOP))


def _finite(values, n: int, what: str) -> None:
    a = np.asarray(values, float)
    if a.shape != (n,) or not np.isfinite(a).all():
        raise PlannerInputError(f"{what}: expected {n} finite numbers (m), got {values!r}")


def check(w: Workspace) -> Workspace:
    """Validate at the boundary: shapes, finite numbers, positive sizes, a bar above the object."""
    _finite(w.object_position, 2, "object_position")
    _finite(w.object_size, 3, "object_size")
    if min(w.object_size) <= 0:
        raise PlannerInputError(f"object_size: extents must be positive, got {w.object_size}")
    b = w.bridge
    _finite(b.deck, 2, "bridge.deck")
    if b.deck[1] <= b.deck[0]:
        raise PlannerInputError(f"bridge.deck: the back {b.deck[1]} must lie behind the front {b.deck[0]}")
    if set(b.pillars) != {"left", "right"}:
        raise PlannerInputError(f"bridge.pillars: expected left and right, got {sorted(b.pillars)}")
    for side, p in b.pillars.items():
        _finite(p, 4, f"bridge.pillars.{side}")
    if not 0 < b.bar_height < b.bar_top:
        raise PlannerInputError(f"bridge: need 0 < bar_height < bar_top, got {b.bar_height}, {b.bar_top}")
    for name, t in w.targets.items():
        _finite(t.position, 2, f"targets.{name}.position")
        _finite(t.size, 2, f"targets.{name}.size")
        if not np.isfinite(t.height) or t.height < -0.01 or min(t.size) <= 0:
            raise PlannerInputError(f"targets.{name}: height {t.height} m, size {t.size} m")
    for o in w.others:
        if not isinstance(o, Box):
            raise PlannerInputError(f"others: expected planner.workspace.Box obstacles, got {type(o).__name__}")
        _finite(o.lower, 3, f"others.{o.name}.lower")
        _finite(o.upper, 3, f"others.{o.name}.upper")
    if not isinstance(w.margins, Margins):
        raise PlannerInputError(f"margins: expected planner.workspace.Margins, got {type(w.margins).__name__}")
    return w
