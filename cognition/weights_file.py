"""Versioned save/load of the learned weights, so what the robot learned survives a restart.

Format (numpy .npz, version 2): `format_version`, `n_sites`, `names` (the connections), and for each name
`<name>/fields` (x_field, y_field), `<name>/p`, `<name>/q`, `<name>/c` (the outer-product terms, rows x
and y); `goal_labels` and `goal_counts`, the task input's memorized experience of goals (Model.remembered).
Version 1 files (no goal counts) still load, with no experience. Written through bus.files (temporary file,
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

FORMAT_VERSION = 2
READS = (1, 2)


def save_weights(path: str | os.PathLike, weights: Mapping[str, LearnedWeights],
                 goal_counts: Mapping[str, float] | None = None) -> Path:
    """Write every learned connection and the goal counts to `path` (.npz); returns the path written."""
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
            loaded = {}
            for name in names:
                w = weights[name]
                fields = [str(s) for s in data[f"{name}/fields"]]
                if fields != [w.x_field, w.y_field]:
                    raise WeightsFileError(f"{path}: {name} connects {fields}, model {[w.x_field, w.y_field]}")
                p, q, c = data[f"{name}/p"], data[f"{name}/q"], data[f"{name}/c"]
                if p.ndim != 2 or p.shape[1] != w.n or q.shape != p.shape or c.shape != (p.shape[0],):
                    raise WeightsFileError(
                        f"{path}: {name} has shapes p{p.shape} q{q.shape} c{c.shape}, model needs (r, {w.n})")
                if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and np.all(np.isfinite(c))):
                    raise WeightsFileError(f"{path}: {name} holds non-finite weights")
                loaded[name] = (p, q, c)
    except WeightsFileError:
        raise
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile) as exc:  # EOFError: an empty file
        raise WeightsFileError(f"{path}: cannot read weights ({exc})") from exc
    for name, (p, q, c) in loaded.items():
        weights[name].set_terms(p, q, c)
    return counts
