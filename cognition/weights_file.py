"""Versioned save/load of the learned weights, so what the robot learned survives a restart.

Format (numpy .npz, version 2): `format_version`, `n_sites`, `names` (the connections), and for each name
`<name>/fields` (x_field, y_field), `<name>/p`, `<name>/q`, `<name>/c` (the outer-product terms, rows x
and y); `goal_labels` and `goal_counts`, the task input's memorized experience of goals (Model.remembered).
Version 3 adds `sequence_names` and, for each, `sequence/<name>/fields|p|q|c`: the predictive links of a
sequence (cognition.sequence), read by `load_sequence_weights` and ignored by `load_weights`, so a model
without sequences reads a version 3 file. Version 1 files (no goal counts) still load, with no experience;
version 1 and 2 files load with no sequence links (naive order). Written through bus.files (temporary file,
fsync, rename), so a crash never leaves half a file.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from bus.files import save_npz
from cognition.couplings import LearnedWeights
from cognition.errors import WeightsFileError

FORMAT_VERSION = 3
READS = (1, 2, 3)


def save_weights(path: str | os.PathLike, weights: Mapping[str, LearnedWeights],
                 goal_counts: Mapping[str, float] | None = None,
                 sequence: Mapping[str, LearnedWeights] | None = None) -> Path:
    """Write every learned connection, the goal counts and the sequence links (if any) to `path` (.npz);
    returns the path written."""
    path = Path(path)
    if not weights:
        raise WeightsFileError("no learned connections to save")
    n = {w.n for w in weights.values()}
    if len(n) != 1:
        raise WeightsFileError(f"connections disagree on the number of sites: {sorted(n)}")
    arrays: dict[str, np.ndarray] = {"format_version": np.array(FORMAT_VERSION),
                                     "n_sites": np.array(n.pop()), "names": np.array(sorted(weights))}
    counts = dict(goal_counts or {})
    arrays["goal_labels"] = np.array(sorted(counts), dtype=str)
    arrays["goal_counts"] = np.array([float(counts[k]) for k in sorted(counts)], dtype=float)
    for name, w in weights.items():
        arrays[f"{name}/fields"] = np.array([w.x_field, w.y_field])
        arrays[f"{name}/p"], arrays[f"{name}/q"], arrays[f"{name}/c"] = w.p, w.q, w.c
    sequence = dict(sequence or {})
    arrays["sequence_names"] = np.array(sorted(sequence), dtype=str)
    for name, w in sequence.items():
        arrays[f"sequence/{name}/fields"] = np.array([w.x_field, w.y_field])
        arrays[f"sequence/{name}/p"], arrays[f"sequence/{name}/q"], arrays[f"sequence/{name}/c"] = w.p, w.q, w.c
    return save_npz(path, **arrays)  # OSError (disk full, permission) is the caller's to report and retry


def load_weights(path: str | os.PathLike, weights: Mapping[str, LearnedWeights]) -> dict[str, float]:
    """Read `path` into the given connections (same names, fields and sites) and return its goal counts,
    or raise WeightsFileError."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            files = set(data.files)
            for key in ("format_version", "n_sites", "names"):
                if key not in files:
                    raise WeightsFileError(f"{path}: not a weights file (missing {key!r})")
            version = int(data["format_version"])
            if version not in READS:
                raise WeightsFileError(f"{path}: format version {version}, this code reads {READS}")
            counts: dict[str, float] = {}
            if version >= 2:
                labels, values = data["goal_labels"], data["goal_counts"]
                if labels.shape != values.shape or labels.ndim != 1 or not np.all(np.isfinite(values)) \
                        or np.any(values < 0):
                    raise WeightsFileError(f"{path}: goal counts malformed ({labels.shape}, {values.shape})")
                counts = {str(k): float(v) for k, v in zip(labels, values)}
            names = [str(s) for s in data["names"]]
            if sorted(names) != sorted(weights):
                raise WeightsFileError(f"{path}: connections {names}, model has {sorted(weights)}")
            loaded = {name: _read_connection(data, path, name, name, weights[name]) for name in names}
    except WeightsFileError:
        raise
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile) as exc:  # EOFError: an empty file
        raise WeightsFileError(f"{path}: cannot read weights ({exc})") from exc
    for name, (p, q, c) in loaded.items():
        weights[name].set_terms(p, q, c)
    return counts


def _read_connection(data, path: Path, key: str, name: str, w: LearnedWeights) -> tuple:
    """(p, q, c) of connection `name` stored under `key`, checked against the model's `w`."""
    fields = [str(s) for s in data[f"{key}/fields"]]
    if fields != [w.x_field, w.y_field]:
        raise WeightsFileError(f"{path}: {name} connects {fields}, model {[w.x_field, w.y_field]}")
    p, q, c = data[f"{key}/p"], data[f"{key}/q"], data[f"{key}/c"]
    if p.ndim != 2 or p.shape[1] != w.n or q.shape != p.shape or c.shape != (p.shape[0],):
        raise WeightsFileError(
            f"{path}: {name} has shapes p{p.shape} q{q.shape} c{c.shape}, model needs (r, {w.n})")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and np.all(np.isfinite(c))):
        raise WeightsFileError(f"{path}: {name} holds non-finite weights")
    return p, q, c


def load_sequence_weights(path: str | os.PathLike, sequence: Mapping[str, LearnedWeights]) -> bool:
    """Read the sequence links of `path` into `sequence` (same names and fields); a file written before
    sequences (version 1 or 2, or no `sequence_names`) leaves them naive (emptied). Returns whether the
    file held sequence links; raises WeightsFileError when it holds ones this model cannot take."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            names = [str(s) for s in data["sequence_names"]] if "sequence_names" in data.files else []
            unknown = sorted(set(names) - set(sequence))
            if unknown:
                raise WeightsFileError(f"{path}: sequence links {unknown}, model has {sorted(sequence)}")
            loaded = {name: _read_connection(data, path, f"sequence/{name}", name, sequence[name])
                      for name in names}
    except WeightsFileError:
        raise
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise WeightsFileError(f"{path}: cannot read sequence links ({exc})") from exc
    for name, w in sequence.items():
        w.set_terms(*(loaded[name] if name in loaded else (np.zeros((0, w.n)), np.zeros((0, w.n)), np.zeros(0))))
    return bool(loaded)
