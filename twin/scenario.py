"""Scenario files (ARCHITECTURE.md section 7): load, validate, default, and write back as TOML.

Pure Python (tomllib, no SAPIEN): the twin, the planner, vision tests and the trial service all read the
same validated `Scenario`. A scenario that cannot be built raises `ScenarioError` naming the key;
`check` also refuses one whose [demonstration] the twin's demonstrator cannot play. `[render]` (brightness,
image noise) says how the twin's cameras see the world (the campaign varies it).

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

    def with_demonstration(self, **changes: Any) -> "Scenario":
        """The same world with another demonstration (how each experiment sets its protocol)."""
        demo = replace(self.demonstration, **changes)
        return validate(replace(self, demonstration=demo))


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
    top = _table(data, "", {"seed", "object", "bridge", "targets", "demonstration", "render"})
    base = Scenario()
    seed = top.get("seed", base.seed)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"seed: expected a non-negative integer, got {seed!r}")

    o = _table(top.get("object", {}), "object", {"position", "size", "color"})
    obj = ObjectSpec(
        position=_vector(o["position"], "object.position", 2) if "position" in o else base.object.position,
        size=_vector(o["size"], "object.size", 3) if "size" in o else base.object.size,
        color=_choice(o.get("color", base.object.color), "object.color", tuple(COLORS)),
    )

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
               {"grip", "transport", "goal", "bar", "occlusion"})
    dd = base.demonstration
    demo = DemonstrationSpec(
        grip=_choice(m.get("grip", dd.grip), "demonstration.grip", GRIPS),
        transport=_choice(m.get("transport", dd.transport), "demonstration.transport", TRANSPORTS),
        goal=_choice(m.get("goal", dd.goal), "demonstration.goal", GOALS),
        bar=_bool(m.get("bar", dd.bar), "demonstration.bar"),
        occlusion=_choice(m.get("occlusion", dd.occlusion), "demonstration.occlusion", OCCLUSIONS),
    )
    r = _table(top.get("render", {}), "render", {"brightness", "noise"})
    render = RenderSpec(brightness=_number(r.get("brightness", base.render.brightness), "render.brightness"),
                        noise=_number(r.get("noise", base.render.noise), "render.noise"))
    return validate(Scenario(seed=seed, object=obj, bridge=bridge, targets=targets, demonstration=demo,
                             render=render))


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


def validate(s: Scenario) -> Scenario:
    """Reject scenarios that cannot be built: sizes, ordering along the transport, reach."""
    ox, oy = s.object.position
    if any(v <= 0.01 or v > 0.20 for v in s.object.size):
        raise ScenarioError(f"object.size: each extent must be in (0.01, 0.20] m, got {s.object.size}")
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
    if b.bar_height <= s.object.size[2]:
        raise ScenarioError("bridge.bar_height: the object does not fit under the bar")
    bx, by = b.position
    front = bx - b.depth / 2
    if ox + s.object.size[0] / 2 >= front - 0.02:
        raise ScenarioError("object.position: the object must stand in front of the bridge (smaller x)")
    _reachable(ox, oy, s.object.size[2] / 2, "object.position")
    for name, t in s.targets.items():
        key = f"targets.{name}"
        tx, ty = t.position
        if not 0.0 <= t.height <= 0.30:
            raise ScenarioError(f"{key}.height: {t.height} m is outside [0, 0.3] m")
        if any(v < max(s.object.size[:2]) or v > 0.40 for v in t.size):
            raise ScenarioError(f"{key}.size: the footprint must hold the object and be at most 0.4 m")
        if tx < front:
            raise ScenarioError(f"{key}.position: the target must lie behind the bridge front (x >= {front:.3f})")
        if abs(ty - by) > b.span / 2:
            raise ScenarioError(f"{key}.position: the target must lie between the pillars (|y - {by}| <= {b.span / 2})")
        _reachable(tx, ty, t.height + s.object.size[2] / 2, f"{key}.position")
    if s.targets["high"].height <= s.targets["low"].height:
        raise ScenarioError("targets.high.height: the high target must be higher than the low one")
    for key, value, (lo, hi) in (("render.brightness", s.render.brightness, BRIGHTNESS_RANGE),
                                 ("render.noise", s.render.noise, NOISE_RANGE)):
        if not lo <= value <= hi:
            raise ScenarioError(f"{key}: {value} is outside [{lo}, {hi}]")
    return s


def check(s: Scenario) -> Scenario:
    """`validate`, and refuse a demonstration the twin's demonstrator cannot play (ScenarioError naming
    `demonstration` and the obstacle): the same test the demonstrator applies (twin.demo_plan.playable)."""
    from twin import demo_plan  # demo_plan imports this module

    validate(s)
    try:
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
    lines = [f"seed = {s.seed}", "", "[object]"]
    for k in ("position", "size", "color"):
        lines.append(f"{k} = {_fmt(getattr(s.object, k))}")
    lines += ["", "[bridge]"]
    for k in ("position", "bar_height", "bar", "depth", "span", "thickness", "pillar_width"):
        lines.append(f"{k} = {_fmt(getattr(s.bridge, k))}")
    lines += ["", "[targets]"]
    for name, t in s.targets.items():
        lines.append(f"{name} = {{position = {_fmt(t.position)}, height = {_fmt(t.height)}, size = {_fmt(t.size)}}}")
    lines += ["", "[demonstration]"]
    for k in ("grip", "transport", "goal", "bar", "occlusion"):
        lines.append(f"{k} = {_fmt(getattr(s.demonstration, k))}")
    if s.render != RenderSpec():
        lines += ["", "[render]"] + [f"{k} = {_fmt(float(getattr(s.render, k)))}" for k in ("brightness", "noise")]
    return "\n".join(lines) + "\n"
