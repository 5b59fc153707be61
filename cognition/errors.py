"""The cognition package's exception tree (see the package docstring)."""

from __future__ import annotations


class CognitionError(Exception):
    """Base of every error raised by cognition/."""


class ParameterError(CognitionError, ValueError):
    """A parameter set is inconsistent (e.g. violates Amari's bistability condition)."""


class InputError(CognitionError, ValueError):
    """A field input given through the public API is malformed (unknown label, out-of-range value)."""


class WeightsFileError(CognitionError):
    """A learned-weights file cannot be read, has the wrong format version, or does not fit the model."""


class NoLinks(CognitionError):
    """No learned links are persisted where they were asked for (run the `train` experiment first).

    `error_kind` is what crosses the bus (bus.errors.ErrorKind "no-links"; declared as text, so cognition/
    needs no bus import): callers act on it (`infer-goal` and `goal-override` run `train` first)."""

    error_kind = "no-links"


class UnreadableLinks(WeightsFileError):
    """A links file exists but cannot be read (truncated, empty, another format or model).

    Error kind "unreadable-links" on the bus: never answered by retraining over the file, which is kept
    for inspection until a trial explicitly asks to overwrite it (TrialStart.overwrite)."""

    error_kind = "unreadable-links"
