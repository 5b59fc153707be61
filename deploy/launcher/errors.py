"""The launcher's exception tree (deploy/launcher*.py); every error it raises on purpose is one of these.

    LaunchError            base of everything below
    ├── ComposeError       the compose file is unreadable or wrong (the text names the service and key)
    └── StackError         the stack cannot be brought up, reached or stopped as asked (already up,
                           not up, not healthy in time, a process group that would not die)
"""

from __future__ import annotations


class LaunchError(Exception):
    """Base class of every launcher error."""


class ComposeError(LaunchError, ValueError):
    """The compose file is invalid; the message names the offending service and key."""


class StackError(LaunchError):
    """The stack is not in the state the command needs, or could not be brought there."""
