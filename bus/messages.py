"""Typed bus messages: frozen dataclasses, each with a schema version, validated on every decode.

Wire form (ARCHITECTURE.md section 3): a msgpack map {"v": VERSION, "t": sim time in s, <fields>};
numpy arrays as the codec's extension type. `encode(msg) -> bytes`; `decode(MsgType, payload) -> msg`
raises BadMessage naming the field and what was wrong. Messages are validated when constructed too, so
a bad value is caught where it is made, not only where it arrives.

How to add a message type (one dataclass, in this module, next to its service's others):

    @dataclass(frozen=True, kw_only=True)
    class Outcome(Message):
        VERSION: ClassVar[int] = 1           # bump when a field changes meaning; old versions are rejected
        placed_at: Literal["high", "low"] | None
        collisions: Annotated[int, Range(0, None)]
        position: Annotated[np.ndarray, Array("float64", (3,))]
        error_m: Annotated[float, AllowNaN()] = math.nan   # fields with defaults may be left out on the wire

Field types: float (finite unless AllowNaN), int, bool, str, bytes, Literal[...], X | None, list[X],
tuple[X, ...], dict[str, X], np.ndarray (with Array(dtype, shape)), other Message types (nested), Any
(plain data, at most bus.validate.MAX_DEPTH deep). Markers (bus.validate): Range, AllowNaN, Array,
KeyChunk (a name that forms a key: camera names), MaxLen (a str, bytes, list or map of at most n items).
`t` (sim time, s) is inherited. MAX_BYTES caps the encoded size (default 8 MiB).

Checks across fields, or of what a field means (an image header against the Frame's size, a camera
matrix, a trajectory's duration), go in the type's `validate(self)`, which raises BadMessage naming the
field; it runs after the field checks, on construction and on decode, so every receiver shares it. Caps a
receiver must honour are ClassVars of the type (e.g. Trajectory.MAX_DURATION_S and MAX_SAMPLES).

Decoding never raises anything but BadMessage: the version is compared type-first, error texts come from
bus.validate.describe (bounded), and any other exception while decoding is turned into a BadMessage.

Codec (issue 15): a type whose fields are all plain data (bus.fastcheck.plain_wire: no `Any`, no nested
message) is encoded and, on its compiled fast path, decoded with msgspec (bus.codec.new_fast_packer,
unpack_fast), the others with msgpack-python; the bytes are the same either way, and the general decode
(every error text) is msgpack-python's for every type.
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal

import numpy as np

from bus import codec, semantic
from bus.errors import BadMessage, ErrorKind
from bus.fastcheck import FieldsCheck, PayloadDecoder, compile_decoder, compile_fields, plain_wire
from bus.validate import AllowNaN, Array, Check, KeyChunk, MaxLen, Range, bounded_repr, compile_check

__all__ = ["Message", "encode", "encoder", "decode", "decoder", "AllowNaN", "Array", "Range", "KeyChunk", "MaxLen", "REGISTRY",
           "Clock", "Frame", "CameraInfo", "Ack", "ErrorReply", "Ping"]

DEFAULT_MAX_BYTES = 8 * 1024 * 1024
# a scenario's TOML text (Stage, RunExperiment): the embedded default is about 1 KiB; twin and
# planner parse it in their loop, so it is capped far below MAX_BYTES
SCENARIO_MAX_CHARS = 64 * 1024
NAME_MAX_CHARS = 64  # labels a peer chooses (experiment names, target names)
MAX_TARGETS = 8  # targets of a Scene: the bridge paradigm has two; PFC holds a few goals at most
MAX_ACTS = 8  # grasp-and-place acts in one demonstrated sequence (issue 16: the paper's next step has two)
REGISTRY: dict[str, type[Message]] = {}  # class name -> type, every message type defined anywhere


@dataclass(frozen=True)
class _Schema:
    fields: tuple[tuple[str, str, Check], ...]  # (name, path for errors, checker)
    names: frozenset[str]
    required: frozenset[str]
    defaults: tuple[tuple[str, Any, Any], ...]  # (name, default, default_factory)
    check_fields: FieldsCheck  # all of `fields` in one compiled function (bus.fastcheck)
    validates: bool  # the type defines validate() (checks across fields or of meaning)
    decode: PayloadDecoder  # wire bytes -> the message, compiled (bus.fastcheck.compile_decoder)
    plain: bool  # every field is plain_wire: msgspec encodes it and unpacks its fast path


_SCHEMAS: dict[type, _Schema] = {}
_PLAIN: set[type] = set()  # the types of plain schemas: encoded with msgspec (a set: one lookup per publish)


@dataclass(frozen=True, kw_only=True)
class Message:
    """Base of every message: a schema version and the sim time `t` in seconds."""

    VERSION: ClassVar[int] = 1
    MAX_BYTES: ClassVar[int] = DEFAULT_MAX_BYTES
    t: float

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        REGISTRY[cls.__name__] = cls

    def __post_init__(self) -> None:
        cls = type(self)
        # frozen: conversions are set through __dict__ (conversion, not mutation)
        schema = _SCHEMAS.get(cls) or _schema(cls)
        schema.check_fields(self.__dict__)
        if schema.validates:
            self.validate()

    def validate(self) -> None:
        """Checks across fields or of what a field means (override; raise BadMessage naming the field)."""


def _is_message(annotation: Any) -> bool:
    return isinstance(annotation, type) and issubclass(annotation, Message)


def _schema(cls: type) -> _Schema:
    schema = _SCHEMAS.get(cls)
    if schema is None:
        hints = typing.get_type_hints(cls, include_extras=True)
        fields = dataclasses.fields(cls)
        checks = tuple((f.name, f"{cls.__name__}.{f.name}", compile_check(hints[f.name], _from_map, _is_message))
                       for f in fields)
        annotated = [(name, path, hints[name], check) for name, path, check in checks]
        check_fields = compile_fields(annotated)
        missing = dataclasses.MISSING
        required = frozenset(f.name for f in fields if f.default is missing and f.default_factory is missing)
        defaults = tuple((f.name, f.default, f.default_factory) for f in fields if f.name not in required)
        validates = cls.validate is not Message.validate
        plain = all(plain_wire(hints[f.name], _is_message) for f in fields)
        decode_payload = compile_decoder(cls, annotated, validates, codec.unpack_fast if plain else codec.unpack_raw,
                                         functools.partial(_decode_slow, cls))
        schema = _SCHEMAS[cls] = _Schema(checks, frozenset(f.name for f in fields), required, defaults,
                                         check_fields, validates, decode_payload, plain)
        if plain:
            _PLAIN.add(cls)
    return schema


def _from_map(cls: type, data: Any, path: str) -> Any:
    """Build a `cls` from its decoded map (which it consumes), checking version, unknown and missing fields.

    Bypasses __init__ so each field is checked exactly once (this is the receive hot path).
    """
    if type(data) is not dict:
        raise BadMessage(f"{path}: expected a map, got {type(data).__name__}")
    schema = _SCHEMAS.get(cls) or _schema(cls)
    version = data.pop("v", None)
    if type(version) is not int or version != cls.VERSION:  # type first: an array's != is elementwise
        raise BadMessage(f"{path}: schema version {bounded_repr(version)} is not {cls.VERSION} ({cls.__name__})")
    if not schema.names.issuperset(data):
        unknown = [k[:40] if type(k) is str else bounded_repr(k) for k in data if k not in schema.names]
        more = f" and {len(unknown) - 5} more" if len(unknown) > 5 else ""
        raise BadMessage(f"{path}: unknown field(s) {', '.join(sorted(unknown[:5]))}{more} for {cls.__name__}")
    if len(data) != len(schema.names):  # encoders send every field: this is the rare path
        if not schema.required.issubset(data):
            missing = sorted(schema.required - data.keys())
            raise BadMessage(f"{path}: missing field(s) {', '.join(missing)} of {cls.__name__}")
        for name, default, factory in schema.defaults:
            if name not in data:
                data[name] = default if factory is dataclasses.MISSING else factory()
    prefix = "" if path == cls.__name__ else f"{path}: "
    try:
        schema.check_fields(data)
    except BadMessage as exc:
        if prefix:
            raise BadMessage(f"{prefix}{exc}") from exc
        raise
    msg = object.__new__(cls)
    msg.__dict__.update(data)
    if schema.validates:
        try:
            msg.validate()
        except BadMessage as exc:
            if prefix:
                raise BadMessage(f"{prefix}{exc}") from exc
            raise
    return msg


def _to_map(msg: Message) -> dict[str, Any]:
    out: dict[str, Any] = {"v": msg.VERSION}
    out.update(msg.__dict__)
    return out


def _default(obj: Any) -> Any:
    if isinstance(obj, Message):
        return _to_map(obj)
    return codec._default(obj)


_fast_pack = codec.new_fast_packer()  # msgspec's: shared by every thread (it keeps no state between calls)


def encode(msg: Message) -> bytes:
    """The wire bytes of `msg`; BadMessage if it is not a Message or exceeds its MAX_BYTES.

    A plain type (every field plain_wire; its schema was compiled when `msg` was built) is packed by
    msgspec, any other by msgpack-python: the same bytes (bus.codec)."""
    return _encode_with(_fast_pack, _slow_pack, msg)


def _slow_pack(data: dict) -> bytes:
    return codec.pack(data, default=_default)  # the per-thread msgpack-python packer


def _encode_with(fast: Callable[[dict], bytes], slow: Callable[[dict], bytes], msg: Message) -> bytes:
    """`encode` with the given packers: `fast` (msgspec's) for plain types, `slow` (msgpack-python's) else."""
    if type(msg) in _PLAIN:  # a Message of a plain schema (the publish hot path)
        pack = fast
    elif isinstance(msg, Message):
        pack = slow
    else:
        raise BadMessage(f"can only encode Message instances, got {type(msg).__name__}")
    data = {"v": msg.VERSION}  # _to_map, inlined (every publish)
    data.update(msg.__dict__)
    try:
        payload = pack(data)
    except BadMessage:
        raise
    except codec.FAST_PACK_ERRORS as exc:  # TypeError, ValueError, OverflowError, RecursionError: as codec.pack
        raise BadMessage(f"cannot encode: {exc}") from exc
    if len(payload) > msg.MAX_BYTES:
        raise _too_large(msg, payload)
    return payload


def encoder() -> Callable[[Message], bytes]:
    """`encode` with packers of its own, for ONE thread only (msgpack-python's Packer keeps its buffer): the
    same bytes and errors, without the per-thread packer lookup (a bus publishes from its event loop alone;
    measured with callgrind, 93-byte Ping: 9.8k -> 8.4k instructions with msgpack-python's Packer; 8.0k ->
    6.0k with msgspec's, issue 15). One body with `encode` (`_encode_with`), bound by a positional partial."""
    return functools.partial(_encode_with, codec.new_fast_packer(), codec.new_packer(_default).pack)


def _too_large(msg: Message, payload: bytes) -> BadMessage:
    return BadMessage(f"{type(msg).__name__}: encoded size {len(payload)} B exceeds the cap of {msg.MAX_BYTES} B")


def decode(cls: type[Message], payload: bytes | bytearray | memoryview) -> Message:
    """Decode and validate one `cls` from wire bytes; BadMessage naming the field on any problem.

    Runs the type's compiled decoder (bus.fastcheck.compile_decoder: the same results and errors as the
    general path below, in one call for what encoders send); `decoder(cls)` hands it out for hot paths."""
    schema = _SCHEMAS.get(cls)
    if schema is None:  # the type's first decode compiles its schema (or names why it cannot)
        return _decode_slow(cls, payload)
    return schema.decode(payload)


def decoder(cls: type[Message]) -> Callable[[bytes | bytearray | memoryview], Message]:
    """`decode(cls, .)` as one function (a subscription's, compiled once): same results, same errors."""
    try:
        return (_SCHEMAS.get(cls) or _schema(cls)).decode
    except Exception:  # not a message type: every payload is refused by decode, naming why
        return functools.partial(_decode_slow, cls)


def _decode_slow(cls: type[Message], payload: bytes | bytearray | memoryview) -> Message:
    """The general decode: every check in turn (fills defaults, names what is wrong)."""
    if len(payload) > cls.MAX_BYTES:
        raise BadMessage(f"{cls.__name__}: payload of {len(payload)} B exceeds the cap of {cls.MAX_BYTES} B")
    try:
        return _from_map(cls, codec.unpack(payload), cls.__name__)
    except BadMessage:
        raise
    except Exception as exc:  # a check that failed in an unforeseen way: still only a bad message
        raise BadMessage(f"{cls.__name__}: payload failed validation: {type(exc).__name__}: "
                         f"{bounded_repr(str(exc))}") from exc


# ---------------------------------------------------------------------------------------------------
# bus-level messages

@dataclass(frozen=True, kw_only=True)
class Ack(Message):
    """A successful reply with nothing else to say."""

    t: float = 0.0
    note: str = ""


@dataclass(frozen=True, kw_only=True)
class ErrorReply(Message):
    """What a request gets when it was not answered with its reply type: `kind` is one of the closed set
    bus.errors.ErrorKind (what the caller can act on), `message` says what was wrong, `error` names the
    exception class on the serving side (for people; callers act on `kind`)."""

    VERSION: ClassVar[int] = 2  # 2: kind is an ErrorKind (it was the exception class name)
    t: float = 0.0
    kind: Annotated[str, MaxLen(NAME_MAX_CHARS)]
    message: Annotated[str, MaxLen(4000)]
    error: Annotated[str, MaxLen(NAME_MAX_CHARS)] = ""

    def validate(self) -> None:
        if self.kind not in ErrorKind._value2member_map_:
            raise BadMessage(f"ErrorReply.kind: {bounded_repr(self.kind)} is not an ErrorKind "
                             f"({', '.join(k.value for k in ErrorKind)})")


@dataclass(frozen=True, kw_only=True)
class Ping(Message):
    """Bench and liveness probe: a sequence number, the sender's clock (ns) and padding."""

    seq: Annotated[int, Range(0, None)]
    sent_ns: int
    pad: bytes = b""


# ---------------------------------------------------------------------------------------------------
# twin

@dataclass(frozen=True, kw_only=True)
class Clock(Message):
    """Sim time published by the twin: `t` (s) after `step` physics steps of `dt` seconds."""

    step: Annotated[int, Range(0, None)]
    dt: Annotated[float, Range(0.0, None)]


@dataclass(frozen=True, kw_only=True)
class Stage(Message):
    """Request on twin/stage: build this scenario (TOML text; empty = the embedded default). Reply: Ack."""

    t: float = 0.0
    scenario: Annotated[str, MaxLen(SCENARIO_MAX_CHARS)] = ""


@dataclass(frozen=True, kw_only=True)
class Reset(Message):
    """Request on twin/reset: object at its start, robot at HOME, the robot's bridge. Reply: Ack."""

    t: float = 0.0


@dataclass(frozen=True, kw_only=True)
class PlayDemo(Message):
    """Request on twin/demo: play the staged demonstration after `lead_in` s of still scene. Reply: DemoDone."""

    t: float = 0.0
    lead_in: Annotated[float, Range(0.0, 10.0)] = 0.5


@dataclass(frozen=True, kw_only=True)
class Calibrate(Message):
    """Request on twin/calibrate: show the checkerboard in `n` poses (deterministic in `seed`), one stereo
    frame each on twin/frame/<camera>, sim time standing still. Reply: Ack (note: the frame indices)."""

    t: float = 0.0
    n: Annotated[int, Range(1, 100)] = 12
    seed: Annotated[int, Range(0, None)] = 0


@dataclass(frozen=True, kw_only=True)
class ObjectRest(Message):
    """Where one object of the world is (issue 16): the target it rests on or None, its centre (m),
    whether it stands upright. Nested in Outcome.objects and DemoDone.objects, keyed by colour."""

    t: float = 0.0
    placed_at: Literal["high", "low"] | None
    position: Annotated[list[float], MaxLen(3)]
    upright: bool


@dataclass(frozen=True, kw_only=True)
class DemoDone(Message):
    """Reply to PlayDemo once the demonstration has ended: where the object came to rest, frames sent."""

    duration: Annotated[float, Range(0.0, None)]  # sim seconds of the act itself
    placed_at: Literal["high", "low"] | None
    frames: Annotated[int, Range(0, None)]  # stereo frames published while it played
    # issue 16: where every object rests after the demonstration, colour -> ObjectRest
    objects: Annotated[dict[Annotated[str, KeyChunk()], ObjectRest], MaxLen(MAX_ACTS)] = dataclasses.field(
        default_factory=dict)


@dataclass(frozen=True, kw_only=True)
class Trajectory(Message):
    """Request on twin/execute: arm waypoints q (N x 6, rad) at times (N, s) and the hand's events
    (twin.execution.Trajectory). Reply: Outcome once the object has come to rest.

    Caps every receiver shares: at most MAX_SAMPLES waypoints spanning at most MAX_DURATION_S. The
    planner's acts take about 5 s in 20-60 waypoints; 60 s and 2048 leave ten times that and keep what a
    receiver precomputes (the twin: a reference per 2 ms physics step) to about 30k steps."""

    MAX_SAMPLES: ClassVar[int] = 2048
    MAX_DURATION_S: ClassVar[float] = 60.0
    MAX_HAND_S: ClassVar[float] = 10.0  # close_s, open_s
    t: float = 0.0
    times: Annotated[np.ndarray, Array("float64", (None,))]
    q: Annotated[np.ndarray, Array("float64", (None, 6))]
    grip: Literal["PG", "FG"] | None = None
    t_close: float | None = None
    t_open: float | None = None
    close_s: Annotated[float, Range(0.0, 10.0)] = 0.8
    open_s: Annotated[float, Range(0.0, 10.0)] = 0.4
    interpolation: Literal["pchip", "min-jerk"] = "pchip"
    # Sequences (issue 16): the object (colour) this act carries, None for the scenario's object; `resume`
    # goes on from the twin's world as the last act left it (no reset; q[0] must be where the arm is).
    object: Annotated[str, MaxLen(NAME_MAX_CHARS)] | None = None
    resume: bool = False

    def validate(self) -> None:
        n = max(self.times.shape[0], self.q.shape[0])
        if n > self.MAX_SAMPLES:
            raise BadMessage(f"Trajectory.times: {n} samples exceed the cap of {self.MAX_SAMPLES}")
        span = float(np.abs(self.times).max(initial=0.0))
        if span > self.MAX_DURATION_S:
            raise BadMessage(f"Trajectory.times: {span:.6g} s exceeds the cap of {self.MAX_DURATION_S} s")
        for name in ("t_close", "t_open"):
            value = getattr(self, name)
            if value is not None and abs(value) > self.MAX_DURATION_S:
                raise BadMessage(f"Trajectory.{name}: {value:.6g} s exceeds the cap of {self.MAX_DURATION_S} s")


@dataclass(frozen=True, kw_only=True)
class Progress(Message):
    """On twin/progress while a demonstration or an execution runs: fraction done and phase."""

    activity: Literal["demonstration", "execution"]
    progress: Annotated[float, Range(0.0, 1.0)]
    phase: str


@dataclass(frozen=True, kw_only=True)
class RobotState(Message):
    """On twin/state: the robot's 22 joints (A1..A6, then the hand's 16; rad, rad/s) and the object."""

    q: Annotated[np.ndarray, Array("float64", (22,))]
    qd: Annotated[np.ndarray, Array("float64", (22,))]
    object_position: Annotated[np.ndarray, Array("float64", (3,))]
    activity: Literal["idle", "demonstration", "execution"]


@dataclass(frozen=True, kw_only=True)
class Outcome(Message):
    """On twin/outcome and as the reply to Trajectory: what the physics says happened."""

    placed_at: Literal["high", "low"] | None
    object_position: Annotated[np.ndarray, Array("float64", (3,))]
    upright: bool
    collisions: Annotated[int, Range(0, None)]
    contacts: list[str]  # "robot link/obstacle" pairs that touched
    duration: Annotated[float, Range(0.0, None)]  # sim seconds until the object rested
    max_tracking_error: Annotated[float, Range(0.0, None)]  # rad
    preempted: bool = False  # a reset, stage or stop ended the execution early: the rest is where it stopped
    preempted_by: str = ""  # the request that preempted it ("reset", "stage", "stop")
    # issue 16: where every object of the world rests after this execution, colour -> ObjectRest
    objects: Annotated[dict[Annotated[str, KeyChunk()], ObjectRest], MaxLen(MAX_ACTS)] = dataclasses.field(
        default_factory=dict)


@dataclass(frozen=True, kw_only=True)
class Stop(Message):
    """Request on twin/stop: end the running activity now (an execution replies with a preempted Outcome);
    the robot holds where it is. Reply: Ack."""

    t: float = 0.0


@dataclass(frozen=True, kw_only=True)
class CheckerboardShown(Message):
    """Reply to Calibrate on twin/calibrate: the stereo frames `first`..`last` (inclusive) show the
    checkerboard, `first` in the reference pose (services/vision/twin_calibration.py)."""

    t: float = 0.0
    first: Annotated[int, Range(0, None)]
    last: Annotated[int, Range(0, None)]


@dataclass(frozen=True, kw_only=True)
class FrameAck(Message):
    """On <consumer>/frame_ack: `consumer` has processed stereo frame `index` (an unpaced twin waits)."""

    consumer: Annotated[str, KeyChunk()]
    index: Annotated[int, Range(0, None)]


# ---------------------------------------------------------------------------------------------------
# camera

@dataclass(frozen=True, kw_only=True)
class Frame(Message):
    """One camera image with its camera name (a key chunk: camera/frame/<name>) and frame index; `width` x
    `height` at most MAX_PIXELS (a 12 MP camera). `encoding`: "png" or "jpeg" (the image file's bytes: a
    decoder compares the image's header with width and height before decoding, bus.semantic.image_size) or
    "rgb8" (the uint8 RGB pixels themselves, row-major, height x width x 3: exactly width * height * 3
    bytes, checked here, so a raw frame of another length is a BadMessage naming both lengths)."""

    MAX_PIXELS: ClassVar[int] = 4096 * 3072
    camera: Annotated[str, KeyChunk()]
    index: Annotated[int, Range(0, None)]
    encoding: Literal["png", "jpeg", "rgb8"]
    data: bytes
    width: Annotated[int, Range(1, 16384)]
    height: Annotated[int, Range(1, 16384)]

    def validate(self) -> None:
        semantic.check_frame(self.width, self.height, self.MAX_PIXELS, self.encoding, self.data)


@dataclass(frozen=True, kw_only=True)
class CameraInfo(Message):
    """A camera's intrinsics K (pixels), distortion coefficients (OpenCV order: 4, 5, 8, 12 or 14) and
    world-from-camera pose (a rigid transform)."""

    camera: Annotated[str, KeyChunk()]
    width: Annotated[int, Range(1, 16384)]
    height: Annotated[int, Range(1, 16384)]
    K: Annotated[np.ndarray, Array("float64", (3, 3))]
    distortion: Annotated[np.ndarray, Array("float64", (None,))]
    pose: Annotated[np.ndarray, Array("float64", (4, 4))]

    def validate(self) -> None:
        semantic.check_intrinsics(self.K, self.distortion)
        semantic.check_rigid(self.pose, "CameraInfo.pose")


# ---------------------------------------------------------------------------------------------------
# tracking (services/nodes/tracking.py; the algorithms are services/vision)

@dataclass(frozen=True, kw_only=True)
class Evidence(Message):
    """What vision saw of the demonstration up to stereo frame `index`: each verdict with a confidence
    in [0, 1]; a label of None with `*_visible` False means not seen (e.g. occluded)."""

    index: Annotated[int, Range(0, None)]
    grip: Literal["PG", "FG"] | None
    grip_confidence: Annotated[float, Range(0.0, 1.0)]
    grip_visible: bool
    transport: Literal["AT", "BT"] | None
    transport_confidence: Annotated[float, Range(0.0, 1.0)]
    transport_visible: bool
    goal: Literal["high", "low"] | None
    goal_confidence: Annotated[float, Range(0.0, 1.0)]
    goal_visible: bool
    color: str | None
    color_confidence: Annotated[float, Range(0.0, 1.0)]
    hand: list[float] | None  # world position (m) this frame, None when not seen
    object: list[float] | None
    # Sequences (issue 16): which act of the demonstration (0-based) these verdicts are about; vision opens
    # act k + 1 when the hand grasps another object. `color` is that act's object.
    act: Annotated[int, Range(0, MAX_ACTS - 1)] = 0
    # The goal is still to come in view (the object in view, not yet set down, no goal verdict yet):
    # cognition holds the means seen until it is not (services/vision/classify.py, issue 12's race),
    # unless the demonstrator works with the robot's own bridge (`demonstrator_bar` == Scene.bar)
    goal_pending: bool = False
    # Whether the bar lay on the pillars for the demonstrator, judged before the lift; None until judged
    # (services.vision.pipeline.DemonstrationTracker.bar)
    demonstrator_bar: bool | None = None

    def validate(self) -> None:
        for name in ("hand", "object"):
            value = getattr(self, name)
            if value is not None and len(value) != 3:
                raise BadMessage(f"Evidence.{name}: expected [x, y, z], got {len(value)} values")


@dataclass(frozen=True, kw_only=True)
class Scene(Message):
    """The configuration structure measured by vision (m, world frame); a target not seen is absent.

    What the planner plans on (services/nodes/planner.py turns it into planner.workspace.Workspace):
    the deck's front and back along x, each pillar's footprint, the bar's underside and top, each
    target's footprint centre, size and surface height, the object's centre and size."""

    VERSION: ClassVar[int] = 2  # 2: deck, pillars, target_sizes, object_size, bar
    bridge_position: list[float]  # centre of the bar, x, y
    bar_height: float  # underside above the table
    bar_top: float
    targets: Annotated[dict[Annotated[str, KeyChunk()], list[float]], MaxLen(MAX_TARGETS)]  # "high" -> [x, y, h]
    object_position: list[float] | None  # the object's centre, x, y, z
    object_color: Annotated[str, MaxLen(NAME_MAX_CHARS)] | None
    markers_seen: Annotated[int, Range(0, None)]
    deck: Annotated[list[float], MaxLen(2)] = dataclasses.field(default_factory=list)  # [front, back] along x
    pillars: Annotated[dict[Annotated[str, KeyChunk()], list[float]], MaxLen(2)] = dataclasses.field(
        default_factory=dict)  # left | right -> footprint [x0, y0, x1, y1]
    target_sizes: Annotated[dict[Annotated[str, KeyChunk()], list[float]], MaxLen(MAX_TARGETS)] = dataclasses.field(
        default_factory=dict)  # name -> [sx, sy] footprint
    object_size: Annotated[list[float], MaxLen(3)] | None = None  # [sx, sy, sz] extents of the object's box
    bar: bool = True  # the bar was seen on the pillars (services.vision.scene.bar_present)
    # issue 16: every object seen, by colour: centre [x, y, z] and extents [sx, sy, sz] (object_position
    # and object_size stay the object of the trial's first act)
    objects: Annotated[dict[Annotated[str, KeyChunk()], list[float]], MaxLen(MAX_ACTS)] = dataclasses.field(
        default_factory=dict)
    object_sizes: Annotated[dict[Annotated[str, KeyChunk()], list[float]], MaxLen(MAX_ACTS)] = dataclasses.field(
        default_factory=dict)

    def validate(self) -> None:
        if len(self.bridge_position) != 2:
            raise BadMessage(f"Scene.bridge_position: expected [x, y], got {len(self.bridge_position)} values")
        if self.object_position is not None and len(self.object_position) not in (2, 3):
            raise BadMessage(f"Scene.object_position: expected [x, y] or [x, y, z], got {len(self.object_position)} "
                             "values")
        for name, value in self.targets.items():
            if len(value) != 3:
                raise BadMessage(f"Scene.targets[{name!r}]: expected [x, y, height], got {len(value)} values")
        if len(self.deck) not in (0, 2):
            raise BadMessage(f"Scene.deck: expected [front, back], got {len(self.deck)} values")
        for field_name, want, what in (("pillars", 4, "[x0, y0, x1, y1]"), ("target_sizes", 2, "[sx, sy]")):
            for name, value in getattr(self, field_name).items():
                if len(value) != want:
                    raise BadMessage(f"Scene.{field_name}[{name!r}]: expected {what}, got {len(value)} values")
        if self.object_size is not None and len(self.object_size) != 3:
            raise BadMessage(f"Scene.object_size: expected [sx, sy, sz], got {len(self.object_size)} values")
        for field_name in ("objects", "object_sizes"):
            for name, value in getattr(self, field_name).items():
                if len(value) != 3:
                    raise BadMessage(f"Scene.{field_name}[{name!r}]: expected 3 values, got {len(value)}")


@dataclass(frozen=True, kw_only=True)
class SceneQuery(Message):
    """Ask the tracking service for its current scene estimate (reply: Scene or ErrorReply)."""

    t: float = 0.0


# ---------------------------------------------------------------------------------------------------
# cognition (services/nodes/cognition.py; the fields are cognition/)

@dataclass(frozen=True, kw_only=True)
class Decision(Message):
    """What the fields decided: goal (PFC), grip and transport (F5), chain (PF); None where no
    self-sustained peak. t_* are the model times (s, = sim time) each peak formed; `complete` when PFC holds
    a goal and F5 one grip and one transport."""

    goal: str | None
    grip: Literal["PG", "FG"] | None
    transport: Literal["AT", "BT"] | None
    chain: Literal["PG-AT", "FG-BT", "PG-BT", "FG-AT"] | None
    t_goal: float | None
    t_grip: float | None
    t_transport: float | None
    t_chain: float | None
    complete: bool
    trial: Annotated[int, Range(0, None)] = 0
    ambiguous: tuple[str, ...] = ()  # categories holding two peaks at once (then their label is None)
    incarnation: str = ""  # the deciding cognition's bus session (TrialStarted.incarnation)
    # Sequences (issue 16): the act (0-based) this decision is for, and the object (its colour) it moves;
    # None where the fields name no object (a single-act trial needs none: there is one object).
    act: Annotated[int, Range(0, MAX_ACTS - 1)] = 0
    object: Annotated[str, MaxLen(NAME_MAX_CHARS)] | None = None


@dataclass(frozen=True, kw_only=True)
class FieldSnapshot(Message):
    """Activation u of every field at sim time `t`: rows in the order of `fields`, one column per site."""

    fields: list[str]
    u: Annotated[np.ndarray, Array("float32", (None, None))]
    pfc_heights: list[float]  # the target heights (m) PFC's first and last site stand for

    def validate(self) -> None:
        if self.u.shape[0] != len(self.fields):
            raise BadMessage(f"FieldSnapshot.u: {self.u.shape[0]} rows for {len(self.fields)} fields")


@dataclass(frozen=True, kw_only=True)
class PlanRequest(Message):
    """Request on planner/plan (covert planning): move the object of the perceived `scene` (tracking's
    Scene of this trial: the planner never sees a scenario) from its start to target `goal` with `grip`
    and `transport`, the arm starting at `start` (A1..A6, rad); `t` is the sim time of the request. With
    `reinforce` the planner publishes R(t) on planner/reinforcement: Reinforcement(r=1, t) when the plan
    reaches the goal posture, then r=0 at t + its learning window (sim time), so cognition integrates
    learning over that window. Reply: PlanReply."""

    VERSION: ClassVar[int] = 2  # 2: `scene` (perceived) replaces `scenario` (the scenario file's text)
    start: Annotated[np.ndarray, Array("float64", (6,))]
    scene: Scene
    goal: Annotated[str, MaxLen(NAME_MAX_CHARS)]
    grip: Literal["PG", "FG"]
    transport: Literal["AT", "BT"]
    reinforce: bool = True
    # Sequences (issue 16): the object (colour, a key of scene.objects) this act moves, None for
    # scene.object_position's; `placed`: the objects earlier acts put down, colour -> target (planner/chain.py)
    object: Annotated[str, MaxLen(NAME_MAX_CHARS)] | None = None
    placed: Annotated[dict[Annotated[str, KeyChunk()], Annotated[str, MaxLen(NAME_MAX_CHARS)]],
                      MaxLen(MAX_ACTS)] = dataclasses.field(default_factory=dict)


@dataclass(frozen=True, kw_only=True)
class PlanReply(Message):
    """The planner's verdict: `ok` with the twin-ready trajectory, or a `reason` a person can read; its
    figures (plan_ms, network_size, wavefront_reach, ...) in `telemetry`."""

    ok: bool
    reason: str
    trajectory: Trajectory | None = None
    telemetry: dict[str, Any] = dataclasses.field(default_factory=dict)


@dataclass(frozen=True, kw_only=True)
class PlanTelemetry(Message):
    """On planner/telemetry after each covert plan: the request, the verdict, the posture network's size,
    how many nodes the transport's wavefront reached, and the chosen transport path (P x 6, rad)."""

    grip: str
    transport: str
    goal: str
    ok: bool
    reason: str
    network_size: Annotated[int, Range(0, None)] = 0
    wavefront_reach: Annotated[int, Range(0, None)] = 0
    plan_ms: Annotated[float, Range(0.0, None)] = 0.0
    path: Annotated[np.ndarray, Array("float64", (None, 6))] = dataclasses.field(
        default_factory=lambda: np.zeros((0, 6)))


@dataclass(frozen=True, kw_only=True)
class Reinforcement(Message):
    """R(t) from covert planning (planner): 1 while planning toward the goal posture succeeds, else 0."""

    r: Annotated[float, Range(0.0, 1.0)]
    goal: str | None = None
    note: str = ""


# ---------------------------------------------------------------------------------------------------
# trial (services/protocol/trial.py: the protocol of one trial over the bus)

@dataclass(frozen=True, kw_only=True)
class TrialStart(Message):
    """Request on cognition/trial (reply: TrialStarted) and tracking/trial (reply: Ack): trial `trial` of
    `experiment` begins. Tracking forgets its scene and demonstration; cognition clears its fields and takes
    its learned links from `weights`: "naive" (none), "links" (the file `train` persisted; error kind
    NoLinks when there is none, UnreadableLinks when it cannot be read) or "keep" (what it holds now).
    `persist`: save the links after each learning event (only `train` does)."""

    t: float = 0.0
    trial: Annotated[int, Range(0, None)]
    experiment: Annotated[str, MaxLen(NAME_MAX_CHARS)]
    weights: Literal["naive", "links", "keep"] = "keep"
    persist: bool = False
    overwrite: bool = False  # persist even over a links file that cannot be read (else kind UnreadableLinks)
    acts: Annotated[int, Range(1, MAX_ACTS)] = 1  # how many grasp-and-place acts the trial's task has (issue 16)


@dataclass(frozen=True, kw_only=True)
class TrialStarted(Message):
    """Cognition's reply to TrialStart: which trial it counts, where its links came from ("naive",
    "links": the persisted file, "kept") and its `incarnation` (the bus session's id: a restarted
    cognition has another, and says so in every Decision)."""

    t: float = 0.0
    trial: Annotated[int, Range(0, None)]
    links: Literal["naive", "links", "kept"]
    incarnation: str


@dataclass(frozen=True, kw_only=True)
class TrialEvent(Message):
    """On trial/events: a protocol step of trial `trial` (start, demonstration, decision, planned,
    executed, result, error) with a readable `text` and its figures in `data`."""

    trial: Annotated[int, Range(0, None)]
    experiment: str
    phase: Literal["start", "demonstration", "decision", "planned", "executed", "result", "error"]
    text: str = ""
    data: dict[str, Any] = dataclasses.field(default_factory=dict)


@dataclass(frozen=True, kw_only=True)
class RunExperiment(Message):
    """Request on trial/run: run one experiment (ARCHITECTURE.md section 6) on the staged stack; `scenario`
    is TOML text (empty: the embedded default), `seed` overrides its seed. Reply: ExperimentReport."""

    t: float = 0.0
    experiment: Literal["train", "copy-means", "infer-goal", "infer-goal-pg", "goal-override"]
    scenario: Annotated[str, MaxLen(SCENARIO_MAX_CHARS)] = ""
    seed: int | None = None
    viapoint: bool = False  # also run the via-point imitator on the experiment's last observation


@dataclass(frozen=True, kw_only=True)
class ExperimentReport(Message):
    """The result of RunExperiment: `report` is the section 6 JSON object (one per trial for `train`);
    `facts` per trial what was demonstrated, observed, decided, planned and executed (and the via-point
    imitator's copy on the last), as services/protocol/campaign.trial_facts writes them."""

    t: float = 0.0
    report: dict[str, Any]
    trials: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    facts: list[dict[str, Any]] = dataclasses.field(default_factory=list)


@dataclass(frozen=True, kw_only=True)
class CalibrateStereo(Message):
    """Request on tracking/calibration: the twin shows its checkerboard (twin/calibrate, `n` poses from
    `seed`) and tracking calibrates the stereo pair from those frames. `reference_corners`: the first
    pose's inner corners in the world (m, row-major from the top left as the cameras see them), the
    operator's fixture; `approx_left_position`: where the left camera is mounted (m, to a few dm).
    Reply: StereoCalibrated (or ErrorReply naming what failed)."""

    t: float = 0.0
    n: Annotated[int, Range(4, 100)] = 12
    seed: Annotated[int, Range(0, None)] = 0
    cols: Annotated[int, Range(2, 64)] = 7
    rows: Annotated[int, Range(2, 64)] = 5
    square: Annotated[float, Range(0.001, 1.0)] = 0.03
    reference_corners: Annotated[np.ndarray, Array("float64", (None, 3))]
    approx_left_position: Annotated[np.ndarray, Array("float64", (3,))]


@dataclass(frozen=True, kw_only=True)
class StereoCalibrated(Message):
    """Reply to CalibrateStereo: the stereo reprojection error, views used and rejected, where it was stored."""

    t: float = 0.0
    rms_px: Annotated[float, Range(0.0, None)]
    views_used: Annotated[int, Range(0, None)]
    views_rejected: Annotated[int, Range(0, None)]
    saved: str = ""
