"""Scenario files (ARCHITECTURE.md section 7): load, validate, default, and write back as TOML.

Pure Python (tomllib, no SAPIEN): the twin, the planner, vision tests and the trial service all read the
same validated `Scenario`. A scenario that cannot be built raises `ScenarioError` naming the key;
`check` also refuses one whose [demonstration] the twin's demonstrator cannot play. `[render]` (brightness,
image noise) says how the twin's cameras see the world (the campaign varies it).

Sequences (issue 16): a world may hold several objects of different colours (`[[objects]]` tables; the
single `[object]` table is the one-object case), and a demonstration may be a sequence of acts
(`[[demonstration.acts]]`, each naming the object it moves by colour, its grip, transport, goal and
occlusion; `bar` stays on [demonstration], one bridge for the whole sequence). A scenario holds them as
`object` (the object act 0 moves: every single-act consumer sees act 0 unchanged), `others` (the rest, in
file order) and `acts` (empty for a single act: `sequence` gives the acts in both cases), and its
`demonstration` carries act 0's keys. Validated: distinct colours, footprints at least OBJECT_GAP apart,
each object in front of the bridge and reachable, each act on an object that exists, each object moved
and each target filled at most once; `check` refuses a sequence the demonstrator cannot play, naming the
act (twin.demo_sequence).

World frame: table top at z = 0, robot base at the origin, x away from the robot, lengths in metres.

The default geometry (why these numbers): the transport runs *away from the robot* (+x), through a bridge
whose bar is a deck 0.12 m deep with its underside at 0.16 m. The low target lies on the table under the
deck, so it is reachable only by pushing the object underneath with the hand beside it (FG + BT): a
top-grasping hand (PG) stacks palm and fingers on the 0.08 m object and does not fit under 0.16 m. The
high target is a 0.12 m platform directly behind the deck: reachable from above (PG + AT), while a
side-grasping hand, which sits on the robot's side of the object, would be inside the deck (FG fails
while the bar is there and works once it is removed). This is the geometry ARCHITECTURE.md section 5
proposes, laid out radially so the KUKA's stretched forearm can pass under the deck.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

GRIPS = ("PG", "FG")
TRANSPORTS = ("AT", "BT")
GOALS = ("high", "low")
OCCLUSIONS = ("none", "after-grasp")
COLORS = {
    # object colours: name -> linear RGB in [0, 1], far apart in YUV chroma for segmentation
    "red": (0.85, 0.08, 0.06),
    "green": (0.10, 0.70, 0.15),
    "blue": (0.08, 0.20, 0.85),
}
# The rest of the palette (vision segments these, so no object colour may share their hue):
GLOVE_PALM = (0.85, 0.10, 0.75)  # magenta: the demonstrator's palm side
GLOVE_BACK = (0.05, 0.75, 0.85)  # cyan: the back of the demonstrator's hand
MARKER = (0.90, 0.80, 0.05)  # yellow: markers on bridge pillars and targets

# KUKA KR 6 R900 sixx (PLATFORM.md): shoulder (A2 axis) position and reach, used for the reach check.
SHOULDER = (0.025, 0.0, 0.400)
ARM_REACH = 0.455 + math.hypot(0.420, 0.035)  # upper arm + forearm to the wrist centre, m
MIN_RADIUS = 0.20  # closer than this to the A1 axis the arm folds into itself
MAX_ACTS = 8  # acts in one sequence (= bus.messages.MAX_ACTS; twin/ does not import the bus)
# Two objects' footprints must be at least this far apart (m): a fingertip of the robot's hand (about
# 0.02 m) must fit between them, or neither could be grasped on that side without pushing the other.
OBJECT_GAP = 0.02


class ScenarioError(ValueError):
    """A scenario that cannot be built; the message names the offending key."""


@dataclass(frozen=True)
class ObjectSpec:
    position: tuple[float, float] = (0.36, 0.0)
    size: tuple[float, float, float] = (0.05, 0.05, 0.08)  # box x, y, z extents (m)
    color: str = "red"


@dataclass(frozen=True)
class BridgeSpec:
    position: tuple[float, float] = (0.56, 0.0)  # centre of the bar (deck), x, y
    bar_height: float = 0.16  # underside of the bar above the table
    bar: bool = True  # bar present for the robot
    depth: float = 0.12  # extent of the bar along x (the transport direction)
    span: float = 0.36  # inner clearance between the pillars, along y
    thickness: float = 0.02
    pillar_width: float = 0.04


@dataclass(frozen=True)
class TargetSpec:
    position: tuple[float, float]
    height: float  # top of the target surface above the table (0 = a pad on the table)
    size: tuple[float, float] = (0.10, 0.10)  # footprint x, y


def _default_targets() -> dict[str, TargetSpec]:
    return {
        "high": TargetSpec(position=(0.69, 0.07), height=0.12),
        "low": TargetSpec(position=(0.56, -0.08), height=0.0),
    }


@dataclass(frozen=True)
class DemonstrationSpec:
    grip: str = "PG"
    transport: str = "AT"
    goal: str = "high"
    bar: bool = True  # bar present for the human
    occlusion: str = "none"


@dataclass(frozen=True)
class ActSpec:
    """One grasp-and-place act of a sequence: the object it moves (its colour), grip, transport, goal and
    whether the view is occluded after this act's grasp."""

    object: str = "red"
    grip: str = "PG"
    transport: str = "AT"
    goal: str = "high"
    occlusion: str = "none"


ACT_KEYS = ("object", "grip", "transport", "goal", "occlusion")


@dataclass(frozen=True)
class RenderSpec:
    """How the cameras see the world: `brightness` scales every light (1 = the default lighting);
    `noise` is the standard deviation of zero-mean Gaussian pixel noise added to each 8-bit colour channel
    of every rendered image (0 = none), drawn from the scenario's seed and the frame's index."""

    brightness: float = 1.0
    noise: float = 0.0


BRIGHTNESS_RANGE = (0.5, 1.6)  # darker than half or brighter than 1.6x the default saturates the glove's chroma
NOISE_RANGE = (0.0, 12.0)  # 8-bit levels


@dataclass(frozen=True)
class Scenario:
    seed: int = 0
    object: ObjectSpec = field(default_factory=ObjectSpec)
    bridge: BridgeSpec = field(default_factory=BridgeSpec)
    targets: dict[str, TargetSpec] = field(default_factory=_default_targets)
    demonstration: DemonstrationSpec = field(default_factory=DemonstrationSpec)
    render: RenderSpec = field(default_factory=RenderSpec)
    others: tuple[ObjectSpec, ...] = ()  # the objects besides `object` (issue 16)
    acts: tuple[ActSpec, ...] = ()  # a demonstrated sequence; empty: the single act `demonstration`

    def with_demonstration(self, **changes: Any) -> "Scenario":
        """The same world with another demonstration (how each experiment sets its protocol)."""
        demo = replace(self.demonstration, **changes)
        return validate(replace(self, demonstration=demo, acts=()))

    def with_acts(self, acts: list[ActSpec] | tuple[ActSpec, ...], bar: bool = True) -> "Scenario":
        """The same objects (wherever they stand) with the demonstration `acts`, in order: `object` becomes
        act 0's object and `demonstration` act 0's keys (ScenarioError for an act on a missing object)."""
        acts = tuple(acts)
        if not acts:
            raise ScenarioError("demonstration.acts: a sequence needs at least one act")
        return validate(_arranged(self.objects, acts, bar, self))

    @property
    def objects(self) -> tuple[ObjectSpec, ...]:
        """Every object in the world, act 0's first."""
        return (self.object, *self.others)

    @property
    def sequence(self) -> tuple[ActSpec, ...]:
        """The demonstrated acts in order (one for a single-act scenario)."""
        if self.acts:
            return self.acts
        d = self.demonstration
        return (ActSpec(self.object.color, d.grip, d.transport, d.goal, d.occlusion),)

    def object_of(self, color: str) -> ObjectSpec:
        """The object of colour `color` (ScenarioError if there is none)."""
        for o in self.objects:
            if o.color == color:
                return o
        raise ScenarioError(f"no {color} object in the scene (objects: {', '.join(o.color for o in self.objects)})")


def _arranged(objects: tuple[ObjectSpec, ...], acts: tuple[ActSpec, ...], bar: bool, base: "Scenario") -> "Scenario":
    """`base` with `objects` and `acts`: act 0's object first, `demonstration` = act 0 (bar `bar`)."""
    first = next((o for o in objects if o.color == acts[0].object), None)
    if first is None:
        raise ScenarioError(f"demonstration.acts[0].object: no {acts[0].object} object in the scene "
                            f"(objects: {', '.join(o.color for o in objects)})")
    a = acts[0]
    demo = DemonstrationSpec(grip=a.grip, transport=a.transport, goal=a.goal, bar=bar, occlusion=a.occlusion)
    others = tuple(o for o in objects if o is not first)
    return replace(base, object=first, others=others, demonstration=demo, acts=acts)


# ---------------------------------------------------------------- parsing


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(f"{key}: expected a finite number, got {value!r}")
    return float(value)


def _vector(value: Any, key: str, n: int) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise ScenarioError(f"{key}: expected a list of {n} numbers, got {value!r}")
    return tuple(_number(v, f"{key}[{i}]") for i, v in enumerate(value))


def _choice(value: Any, key: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ScenarioError(f"{key}: expected one of {', '.join(choices)}, got {value!r}")
    return value


def _bool(value: Any, key: str) -> bool:
    if not isinstance(value, bool):
        raise ScenarioError(f"{key}: expected true or false, got {value!r}")
    return value


def _table(data: Any, key: str, allowed: set[str]) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise ScenarioError(f"{key}: expected a table, got {data!r}")
    unknown = sorted(set(data) - allowed)
    if unknown:
        where = f"{key}." if key else ""
        raise ScenarioError(f"{where}{unknown[0]}: unknown key (allowed: {', '.join(sorted(allowed))})")
    return data


def from_dict(data: dict[str, Any]) -> Scenario:
    """Build a validated Scenario from a parsed TOML mapping; missing keys take the defaults."""
    top = _table(data, "", {"seed", "object", "objects", "bridge", "targets", "demonstration", "render"})
    base = Scenario()
    seed = top.get("seed", base.seed)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"seed: expected a non-negative integer, got {seed!r}")

    if "object" in top and "objects" in top:
        raise ScenarioError("objects: give either [object] or [[objects]], not both")
    if "objects" in top:
        tables = top["objects"]
        if not isinstance(tables, list) or not tables:
            raise ScenarioError(f"objects: expected a non-empty array of tables ([[objects]]), got {tables!r}")
        if len(tables) > len(COLORS):
            raise ScenarioError(f"objects: at most {len(COLORS)} objects (one per colour), got {len(tables)}")
        objects = tuple(_object(o, f"objects[{i}]", base.object) for i, o in enumerate(tables))
    else:
        objects = (_object(top.get("object", {}), "object", base.object),)

    b = _table(top.get("bridge", {}), "bridge",
               {"position", "bar_height", "bar", "depth", "span", "thickness", "pillar_width"})
    d = base.bridge
    bridge = BridgeSpec(
        position=_vector(b["position"], "bridge.position", 2) if "position" in b else d.position,
        bar_height=_number(b.get("bar_height", d.bar_height), "bridge.bar_height"),
        bar=_bool(b.get("bar", d.bar), "bridge.bar"),
        depth=_number(b.get("depth", d.depth), "bridge.depth"),
        span=_number(b.get("span", d.span), "bridge.span"),
        thickness=_number(b.get("thickness", d.thickness), "bridge.thickness"),
        pillar_width=_number(b.get("pillar_width", d.pillar_width), "bridge.pillar_width"),
    )

    t = _table(top.get("targets", {}), "targets", set(GOALS))
    targets = dict(base.targets)
    for name, spec in t.items():
        key = f"targets.{name}"
        s = _table(spec, key, {"position", "height", "size"})
        old = targets[name]
        targets[name] = TargetSpec(
            position=_vector(s["position"], f"{key}.position", 2) if "position" in s else old.position,
            height=_number(s.get("height", old.height), f"{key}.height"),
            size=_vector(s["size"], f"{key}.size", 2) if "size" in s else old.size,
        )

    m = _table(top.get("demonstration", {}), "demonstration",
               {"grip", "transport", "goal", "bar", "occlusion", "acts"})
    dd = base.demonstration
    bar = _bool(m.get("bar", dd.bar), "demonstration.bar")
    r = _table(top.get("render", {}), "render", {"brightness", "noise"})
    render = RenderSpec(brightness=_number(r.get("brightness", base.render.brightness), "render.brightness"),
                        noise=_number(r.get("noise", base.render.noise), "render.noise"))
    world = Scenario(seed=seed, object=objects[0], others=objects[1:], bridge=bridge, targets=targets,
                     render=render)
    if "acts" in m:
        both = sorted(set(m) & {"grip", "transport", "goal", "occlusion"})
        if both:
            raise ScenarioError(f"demonstration.{both[0]}: give the act's keys in [[demonstration.acts]], "
                                "not beside them")
        tables = m["acts"]
        if not isinstance(tables, list) or not tables:
            raise ScenarioError(f"demonstration.acts: expected a non-empty array of tables "
                                f"([[demonstration.acts]]), got {tables!r}")
        if len(tables) > MAX_ACTS:
            raise ScenarioError(f"demonstration.acts: at most {MAX_ACTS} acts, got {len(tables)}")
        acts = tuple(_act(a, f"demonstration.acts[{i}]") for i, a in enumerate(tables))
        return validate(_arranged(objects, acts, bar, world))
    demo = DemonstrationSpec(
        grip=_choice(m.get("grip", dd.grip), "demonstration.grip", GRIPS),
        transport=_choice(m.get("transport", dd.transport), "demonstration.transport", TRANSPORTS),
        goal=_choice(m.get("goal", dd.goal), "demonstration.goal", GOALS),
        bar=bar,
        occlusion=_choice(m.get("occlusion", dd.occlusion), "demonstration.occlusion", OCCLUSIONS),
    )
    return validate(replace(world, demonstration=demo))


def _object(data: Any, key: str, default: ObjectSpec) -> ObjectSpec:
    o = _table(data, key, {"position", "size", "color"})
    return ObjectSpec(
        position=_vector(o["position"], f"{key}.position", 2) if "position" in o else default.position,
        size=_vector(o["size"], f"{key}.size", 3) if "size" in o else default.size,
        color=_choice(o.get("color", default.color), f"{key}.color", tuple(COLORS)),
    )


def _act(data: Any, key: str) -> ActSpec:
    a = _table(data, key, set(ACT_KEYS))
    if "object" not in a:
        raise ScenarioError(f"{key}.object: every act names the object it moves (its colour)")
    d = ActSpec()
    return ActSpec(object=_choice(a["object"], f"{key}.object", tuple(COLORS)),
                   grip=_choice(a.get("grip", d.grip), f"{key}.grip", GRIPS),
                   transport=_choice(a.get("transport", d.transport), f"{key}.transport", TRANSPORTS),
                   goal=_choice(a.get("goal", d.goal), f"{key}.goal", GOALS),
                   occlusion=_choice(a.get("occlusion", d.occlusion), f"{key}.occlusion", OCCLUSIONS))


def loads(text: str) -> Scenario:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"not valid TOML: {exc}") from exc
    return from_dict(data)


def load(path: str | Path) -> Scenario:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario {path}: {exc.strerror}") from exc
    return loads(text)


def default() -> Scenario:
    """The embedded default scenario."""
    return validate(Scenario())


# ---------------------------------------------------------------- validation


def _reachable(x: float, y: float, z: float, key: str) -> None:
    radius = math.hypot(x, y)
    if radius < MIN_RADIUS:
        raise ScenarioError(f"{key}: {radius:.3f} m from the robot base axis is too close (min {MIN_RADIUS} m)")
    sx, sy, sz = SHOULDER
    # The wrist centre sits about a hand length (0.15 m) from the grasp point.
    if math.dist((x, y, z), (sx, sy, sz)) > ARM_REACH + 0.15 - 0.02:
        raise ScenarioError(f"{key}: ({x:.3f}, {y:.3f}, {z:.3f}) is out of the arm's reach")


def _object_key(s: Scenario, i: int) -> str:
    return "object" if not s.others else f"objects[{i}]"


def _validate_object(s: Scenario, o: ObjectSpec, key: str) -> None:
    ox, oy = o.position
    if any(v <= 0.01 or v > 0.20 for v in o.size):
        raise ScenarioError(f"{key}.size: each extent must be in (0.01, 0.20] m, got {o.size}")
    b = s.bridge
    if b.bar_height <= o.size[2]:
        raise ScenarioError(f"bridge.bar_height: the {o.color} object does not fit under the bar")
    front = b.position[0] - b.depth / 2
    if ox + o.size[0] / 2 >= front - 0.02:
        raise ScenarioError(f"{key}.position: the object must stand in front of the bridge (smaller x)")
    _reachable(ox, oy, o.size[2] / 2, f"{key}.position")


def _gap(a: ObjectSpec, b: ObjectSpec) -> float:
    """The clear distance between two footprints (m): the larger of the x and y gaps (negative: overlap)."""
    return max(abs(a.position[i] - b.position[i]) - (a.size[i] + b.size[i]) / 2 for i in (0, 1))


def _validate_objects(s: Scenario) -> None:
    objects = s.objects
    for i, o in enumerate(objects):
        key = _object_key(s, i)
        _validate_object(s, o, key)
        for j, p in enumerate(objects[:i]):
            if p.color == o.color:
                raise ScenarioError(f"{key}.color: {o.color} is already the colour of {_object_key(s, j)} "
                                    "(vision tells objects apart by colour)")
            if _gap(o, p) < OBJECT_GAP:
                raise ScenarioError(f"{key}.position: the {o.color} object is {_gap(o, p) * 100:.1f} cm from the "
                                    f"{p.color} one (overlapping or closer than {OBJECT_GAP * 100:.0f} cm)")
    moved: dict[str, int] = {}
    filled: dict[str, int] = {}
    colours = [o.color for o in objects]
    for k, a in enumerate(s.acts):
        key = f"demonstration.acts[{k}]"
        for name, choices in (("object", tuple(COLORS)), ("grip", GRIPS), ("transport", TRANSPORTS),
                              ("goal", GOALS), ("occlusion", OCCLUSIONS)):
            _choice(getattr(a, name), f"{key}.{name}", choices)
        if a.object not in colours:
            raise ScenarioError(f"{key}.object: no {a.object} object in the scene (objects: {', '.join(colours)})")
        if a.object in moved:
            raise ScenarioError(f"{key}.object: the {a.object} object is already moved by act {moved[a.object]} "
                                "(each object is moved once in a sequence)")
        if a.goal in filled:
            raise ScenarioError(f"{key}.goal: target {a.goal} already holds the object of act {filled[a.goal]}")
        moved[a.object], filled[a.goal] = k, k
    if s.acts:
        a, d = s.acts[0], s.demonstration
        if len(s.acts) > MAX_ACTS:
            raise ScenarioError(f"demonstration.acts: at most {MAX_ACTS} acts, got {len(s.acts)}")
        if (a.object, a.grip, a.transport, a.goal, a.occlusion) != (s.object.color, d.grip, d.transport, d.goal,
                                                                    d.occlusion):
            raise ScenarioError("demonstration: act 0 and [demonstration] disagree (build a sequence with "
                                "Scenario.with_acts)")


def validate(s: Scenario) -> Scenario:
    """Reject scenarios that cannot be built: sizes, ordering along the transport, reach; several objects
    (distinct colours, apart, each reachable) and the acts of a sequence (see the module docstring)."""
    _validate_objects(s)
    b = s.bridge
    for key, value, lo, hi in (
        ("bridge.bar_height", b.bar_height, 0.05, 0.40),
        ("bridge.depth", b.depth, 0.02, 0.40),
        ("bridge.span", b.span, 0.10, 0.80),
        ("bridge.thickness", b.thickness, 0.005, 0.10),
        ("bridge.pillar_width", b.pillar_width, 0.01, 0.20),
    ):
        if not lo <= value <= hi:
            raise ScenarioError(f"{key}: {value} m is outside [{lo}, {hi}] m")
    bx, by = b.position
    front = bx - b.depth / 2
    biggest = max(max(o.size[:2]) for o in s.objects)
    for name, t in s.targets.items():
        key = f"targets.{name}"
        tx, ty = t.position
        if not 0.0 <= t.height <= 0.30:
            raise ScenarioError(f"{key}.height: {t.height} m is outside [0, 0.3] m")
        if any(v < biggest or v > 0.40 for v in t.size):
            raise ScenarioError(f"{key}.size: the footprint must hold the object and be at most 0.4 m")
        if tx < front:
            raise ScenarioError(f"{key}.position: the target must lie behind the bridge front (x >= {front:.3f})")
        if abs(ty - by) > b.span / 2:
            raise ScenarioError(f"{key}.position: the target must lie between the pillars (|y - {by}| <= {b.span / 2})")
        _reachable(tx, ty, t.height + max(o.size[2] for o in s.objects) / 2, f"{key}.position")
    if s.targets["high"].height <= s.targets["low"].height:
        raise ScenarioError("targets.high.height: the high target must be higher than the low one")
    for key, value, (lo, hi) in (("render.brightness", s.render.brightness, BRIGHTNESS_RANGE),
                                 ("render.noise", s.render.noise, NOISE_RANGE)):
        if not lo <= value <= hi:
            raise ScenarioError(f"{key}: {value} is outside [{lo}, {hi}]")
    return s


def check(s: Scenario) -> Scenario:
    """`validate`, and refuse a demonstration the twin's demonstrator cannot play (ScenarioError naming
    `demonstration`, the act of a sequence and the obstacle): the same test the demonstrator applies
    (twin.demo_plan.playable for one act, twin.demo_sequence.playable for a sequence)."""
    from twin import demo_plan, demo_sequence  # both import this module

    validate(s)
    try:
        if s.acts or s.others:
            demo_sequence.playable(s)
        else:
            demo_plan.playable(s)
    except demo_plan.ClearanceError as exc:
        raise ScenarioError(f"demonstration: the demonstrator cannot play it: {exc}") from exc
    return s


# ---------------------------------------------------------------- writing


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return repr(round(value, 6))
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return str(value)


def dumps(s: Scenario) -> str:
    """The scenario as TOML; `loads(dumps(s)) == s`."""
    lines = [f"seed = {s.seed}"]
    for o in s.objects:
        lines += ["", "[[objects]]" if s.others else "[object]"]
        for k in ("position", "size", "color"):
            lines.append(f"{k} = {_fmt(getattr(o, k))}")
    lines += ["", "[bridge]"]
    for k in ("position", "bar_height", "bar", "depth", "span", "thickness", "pillar_width"):
        lines.append(f"{k} = {_fmt(getattr(s.bridge, k))}")
    lines += ["", "[targets]"]
    for name, t in s.targets.items():
        lines.append(f"{name} = {{position = {_fmt(t.position)}, height = {_fmt(t.height)}, size = {_fmt(t.size)}}}")
    lines += ["", "[demonstration]"]
    for k in ("bar",) if s.acts else ("grip", "transport", "goal", "bar", "occlusion"):
        lines.append(f"{k} = {_fmt(getattr(s.demonstration, k))}")
    for a in s.acts:
        lines += ["", "[[demonstration.acts]]"] + [f"{k} = {_fmt(getattr(a, k))}" for k in ACT_KEYS]
    if s.render != RenderSpec():
        lines += ["", "[render]"] + [f"{k} = {_fmt(float(getattr(s.render, k)))}" for k in ("brightness", "noise")]
    return "\n".join(lines) + "\n"
