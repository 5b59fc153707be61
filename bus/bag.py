"""Bus sessions as MCAP files (the format of ROS 2 bags and Foxglove): what `record` writes and `replay` reads.

Layout of a file written by `BagWriter` (readable by any MCAP tool):
- one channel per key: topic = the key as recorded (`mf/<cell>/...`), message encoding "msgpack" (the
  payload exactly as it crossed the bus), metadata {"type": message type name or "", "version": its
  schema version};
- one schema per message type: name = the type name, encoding "jsonschema", data = bus.schema.json_schema;
  a key the registry (bus/registry.py) does not know gets schema id 0 (none) and type "";
- each message: log_time = wall clock at receipt (ns since the epoch), publish_time = its sim time `t` in
  ns (0 when the payload has no `t`), sequence = its number on that channel;
- a metadata record "mirrorfield" with the cell, what was asked to be recorded and when.

`read(path, keys)` returns the records in replay order: sim time, then arrival (a stable sort), so
messages published at one sim time by several services keep the order in which they were seen.

Errors: BagError (a BusError) names the file and what is wrong with it.
"""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from bus import codec, registry
from bus.errors import BadMessage, BusConfigError, BusError
from bus.keys import parse
from bus.schema import json_schema

ENCODING = "msgpack"
PROFILE = "mirrorfield"
FORMAT = "mirrorfield-bag 1"


class BagError(BusError):
    """An MCAP file that cannot be read as a recording of the bus (the text names the file)."""


@dataclass(frozen=True)
class Record:
    """One recorded message."""

    key: str
    type: str  # message type name, "" for a key the registry does not know
    payload: bytes
    sim_time: float  # s
    log_time_ns: int


def sim_time_of(payload: bytes) -> float | None:
    """The `t` (s) of a bus payload, None when it is not a map with a numeric `t`."""
    try:
        data = codec.unpack(payload)
    except BadMessage:
        return None
    t = data.get("t") if isinstance(data, dict) else None
    return float(t) if isinstance(t, (int, float)) and not isinstance(t, bool) else None


def type_of(key: str) -> type | None:
    try:
        topic = registry.lookup(key)
    except BusConfigError:
        return None
    return None if topic is None else topic.message


class BagWriter:
    """Writes bus messages into an MCAP file; `close()` (idempotent) writes the summary and footer."""

    def __init__(self, output: str | Path | IO[bytes], metadata: dict[str, str] | None = None) -> None:
        self._file = open(output, "wb") if isinstance(output, (str, Path)) else output  # noqa: SIM115
        self._owns = isinstance(output, (str, Path))
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=f"{FORMAT} (mcap-python)")
        self._writer.add_metadata("mirrorfield", {"format": FORMAT, **(metadata or {})})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self.count = 0
        self.bytes = 0
        self._closed = False

    def _channel(self, key: str) -> int:
        channel = self._channels.get(key)
        if channel is None:
            cls = type_of(key)
            schema = 0
            if cls is not None:
                schema = self._schemas.get(cls.__name__, 0)
                if not schema:
                    data = json.dumps(json_schema(cls)).encode()
                    schema = self._schemas[cls.__name__] = self._writer.register_schema(
                        name=cls.__name__, encoding="jsonschema", data=data)
            meta = {"type": cls.__name__ if cls else "", "version": str(cls.VERSION) if cls else ""}
            channel = self._channels[key] = self._writer.register_channel(key, ENCODING, schema, meta)
            self._sequence[channel] = 0
        return channel

    def write(self, key: str, payload: bytes, log_time_ns: int | None = None) -> None:
        """One message as it crossed the bus on `key`."""
        if self._closed:
            raise BagError("write after close")
        channel = self._channel(key)
        t = sim_time_of(payload)
        self._writer.add_message(channel, log_time=time.time_ns() if log_time_ns is None else log_time_ns,
                                 data=payload, publish_time=max(0, round((t or 0.0) * 1e9)),
                                 sequence=self._sequence[channel])
        self._sequence[channel] += 1
        self.count += 1
        self.bytes += len(payload)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        if self._owns:
            self._file.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def read(path: str | Path, keys=None) -> tuple[dict[str, str], list[Record]]:
    """(the "mirrorfield" metadata, the records whose key `keys(key)` accepts, in replay order)."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            meta: dict[str, str] = {}
            for m in reader.iter_metadata():
                if m.name == "mirrorfield":
                    meta = dict(m.metadata)
            records = []
            for _schema, channel, message in reader.iter_messages(log_time_order=True):
                if keys is not None and not keys(channel.topic):
                    continue
                if channel.message_encoding != ENCODING:
                    raise BagError(f"{path}: channel {channel.topic} is {channel.message_encoding!r}, not {ENCODING}")
                records.append(Record(channel.topic, channel.metadata.get("type", ""), bytes(message.data),
                                      message.publish_time / 1e9, message.log_time))
    except FileNotFoundError:
        raise BagError(f"{path}: no such file") from None
    except BagError:
        raise
    except (McapError, ValueError, KeyError, OSError, struct.error, EOFError) as exc:
        raise BagError(f"{path}: not a readable MCAP recording ({type(exc).__name__}: {exc})") from exc
    records.sort(key=lambda r: (r.sim_time, r.log_time_ns))
    return meta, records


def recorded_cell(records: list[Record]) -> str | None:
    """The cell the keys were recorded in (None for an empty recording)."""
    for r in records:
        try:
            return parse(r.key)[0]
        except BusConfigError:
            continue
    return None
