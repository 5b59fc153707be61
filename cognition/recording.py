"""What the fields did in a run, as a file: one msgpack record per field snapshot, appended as they happen.

The cognition service writes it into the run directory (services/nodes/cognition.py); `mirrorfield
figures --run` reads it back to draw Figs. 4-6 from a real run. A record:
    {"t": sim time (s), "trial": observation number, "label": the trial's name ("" before any TrialStart),
     "fields": [field names], "n": sites, "u": float32 bytes (fields x n),
     "inputs": {"grip", "transport", "placed", "cue": label or None},
     "decision": {"goal", "grip", "transport", "chain": label or None, "t_<each>": sim time or None, "complete"}}
Records are self-contained and appended with one write each, so a run cut short leaves a readable
prefix: `read_records` stops at a truncated last record.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import msgpack
import numpy as np


@dataclass(frozen=True)
class Record:
    t: float
    trial: int
    label: str
    fields: tuple[str, ...]
    u: np.ndarray                      # (fields, n) float32
    inputs: dict
    decision: dict


class SnapshotWriter:
    """Appends records to `path` (created with its folder); `close()` is idempotent."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "ab")
        self._packer = msgpack.Packer(use_bin_type=True)

    def write(self, t: float, trial: int, label: str, fields, u: np.ndarray, inputs: dict, decision: dict) -> None:
        u = np.ascontiguousarray(u, dtype=np.float32)
        self._fh.write(self._packer.pack({"t": float(t), "trial": int(trial), "label": str(label),
                                          "fields": list(fields), "n": int(u.shape[1]), "u": u.tobytes(),
                                          "inputs": inputs, "decision": decision}))
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


def read_records(path: str | os.PathLike) -> list[Record]:
    """Every complete record of a snapshot file, in order (a truncated tail is ignored)."""
    out: list[Record] = []
    unpacker = msgpack.Unpacker(raw=False)
    with open(path, "rb") as fh:
        unpacker.feed(fh.read())
    try:
        for r in unpacker:
            fields = tuple(r["fields"])
            u = np.frombuffer(r["u"], dtype=np.float32).reshape(len(fields), int(r["n"]))
            out.append(Record(float(r["t"]), int(r["trial"]), str(r["label"]), fields, u,
                              dict(r["inputs"]), dict(r["decision"])))
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError, KeyError, TypeError):
        pass
    return out
