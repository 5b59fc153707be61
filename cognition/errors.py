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
