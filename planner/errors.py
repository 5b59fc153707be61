"""The planner's exception tree (see planner/__init__.py).

PlannerError
 +-- PlannerInputError (also ValueError): a bad argument at a public entry point, named in the message
 +-- RobotModelError: a robot description (URDF) that cannot be read into the planner's model
 +-- NetworkCacheError: a cached posture network that does not match what was asked for

An unreachable goal is *not* an exception: covert planning returns a failed PlanResult with a reason.
"""

from __future__ import annotations


class PlannerError(Exception):
    """Base of every error the planner raises."""


class PlannerInputError(PlannerError, ValueError):
    """A bad argument at a public entry point; the message names it."""


class RobotModelError(PlannerError):
    """A robot description that cannot be turned into the planner's kinematic model."""


class NetworkCacheError(PlannerError):
    """A cached posture network that is unreadable or was built for another robot or scene."""
