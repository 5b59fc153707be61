"""Compose scalar syntax, as docker compose reads it: `${VAR:-default}` interpolation and durations ("1m30s").

Interpolation (compose specification, "Interpolation"), applied to every string value after YAML parsing:

    $VAR  ${VAR}          the value, or "" when unset (reported in `missing`)
    ${VAR:-default}       default when VAR is unset or empty      ${VAR-default}  only when unset
    ${VAR:?message}       error when unset or empty                ${VAR?message}  only when unset
    ${VAR:+replacement}   replacement when VAR is set and non-empty ${VAR+repl}    when set
    $$                    a literal "$"

Defaults do not nest (`${A:-${B}}` is rejected with a clear error rather than half-substituted).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from deploy.launcher.errors import ComposeError

_NAME = r"[A-Za-z_][A-Za-z0-9_]*"
_TOKEN_RE = re.compile(r"\$(?:(\$)|\{([^}]*)\}|(" + _NAME + r"))")
_BRACED_RE = re.compile(r"^(" + _NAME + r")(?:(:?[-?+])(.*))?$", re.DOTALL)
_DURATION_RE = re.compile(r"(\d+(?:\.\d+)?)(us|ms|s|m|h)")
_UNITS_S = {"us": 1e-6, "ms": 1e-3, "s": 1.0, "m": 60.0, "h": 3600.0}


def interpolate(text: str, env: Mapping[str, str], where: str, missing: set[str] | None = None) -> str:
    """`text` with every `$VAR` form substituted from `env`; `where` names the key in error messages."""

    def substitute(match: re.Match[str]) -> str:
        dollar, braced, bare = match.groups()
        if dollar:
            return "$"
        if bare:
            return _lookup(bare, env, missing)
        parsed = _BRACED_RE.match(braced)
        if parsed is None:
            raise ComposeError(f"{where}: bad interpolation '${{{braced}}}' (expected ${{NAME}}, "
                               "${NAME:-default}, ${NAME:?message} or ${NAME:+value})")
        name, op, arg = parsed.groups()
        if arg is not None and "${" in arg:
            raise ComposeError(f"{where}: nested interpolation in '${{{braced}}}' is not supported")
        value = env.get(name)
        unset_or_empty = value is None or (op is not None and op.startswith(":") and value == "")
        if op is None:
            return _lookup(name, env, missing)
        if op.endswith("-"):
            return arg if unset_or_empty else value
        if op.endswith("?"):
            if unset_or_empty:
                raise ComposeError(f"{where}: required variable {name} is not set: {arg or 'no message'}")
            return value
        return "" if unset_or_empty else arg  # ":+" / "+"

    return _TOKEN_RE.sub(substitute, text)


def interpolate_tree(data: Any, env: Mapping[str, str], where: str = "",
                     missing: set[str] | None = None) -> Any:
    """A copy of a parsed YAML tree with every string value interpolated (keys are left as they are)."""
    if isinstance(data, str):
        return interpolate(data, env, where or "value", missing)
    if isinstance(data, dict):
        return {k: interpolate_tree(v, env, f"{where}.{k}" if where else str(k), missing)
                for k, v in data.items()}
    if isinstance(data, list):
        return [interpolate_tree(v, env, f"{where}[{i}]", missing) for i, v in enumerate(data)]
    return data


def parse_duration(value: Any, where: str) -> float:
    """Seconds from a compose duration ("1m30s", "500ms", "2.5s") or a plain number of seconds."""
    if isinstance(value, bool):
        raise ComposeError(f"{where}: {value!r} is not a duration like '2s' or '500ms'")
    if isinstance(value, (int, float)):
        if value < 0:
            raise ComposeError(f"{where}: duration {value!r} is negative")
        return float(value)
    if isinstance(value, str):
        text = value.strip()
        parts = _DURATION_RE.findall(text)
        if text and "".join(n + u for n, u in parts) == text:
            return sum(float(n) * _UNITS_S[u] for n, u in parts)
    raise ComposeError(f"{where}: {value!r} is not a duration like '2s', '500ms' or '1m30s'")


def _lookup(name: str, env: Mapping[str, str], missing: set[str] | None) -> str:
    if name not in env and missing is not None:
        missing.add(name)
    return env.get(name, "")
