"""Shared result types: :class:`Status` codes, padded :class:`Path` and :class:`PlanResult`.

Failures inside compiled code are data (STYLE §12): every problem of a batch carries a ``Status``
and a success flag; nothing raises on a traced value.
"""

from __future__ import annotations

import enum
from typing import Any, NamedTuple

import jax

Array = jax.Array


class Status(enum.IntEnum):
    """Outcome of one planning problem (int32 in arrays)."""

    SUCCESS = 0  # a path was found, smoothed/checked and (if asked) validated
    NOT_RUN = 1  # the stage did not run for this problem (e.g. padding)
    REACHED = 2  # APF (or a stage) reached the goal; not yet checked by the pipeline
    LOCAL_MINIMUM = 3  # eq. 9 fired: the configuration stalls away from the goal
    MAX_STEPS = 4  # the step / iteration / node budget ran out
    START_IN_COLLISION = 5
    GOAL_IN_COLLISION = 6
    OUT_OF_LIMITS = 7  # start or goal outside the joint limits
    NO_ESCAPE = 8  # the A* escape found no path to the temporary target
    RRT_FAILED = 9  # the IRRT re-planner found no path within its budget
    PATH_IN_COLLISION = 10  # a produced path failed the dense JAX re-check
    VALIDATION_FAILED = 11  # MuJoCo/MJX found a contact, or the path misses start/goal/limits
    IK_FAILED = 12  # no collision-free goal configuration for the target


class Path(NamedTuple):
    """A padded joint-space path: ``waypoints [..., W, n]`` rad, ``n_waypoints [...]`` int32.

    Entries past ``n_waypoints`` repeat the last waypoint, so a padded path is still a valid path.
    """

    waypoints: Array
    n_waypoints: Array


class PlanResult(NamedTuple):
    """Result of :func:`jaxplan.plan` / :func:`jaxplan.plan_batch` (leading batch axis B for a batch).

    Attributes:
      path: [B, W, n] rad, padded waypoints (past ``n_waypoints`` the goal repeats).
      n_waypoints: [B] int32.
      success: [B] bool.
      status: [B] int32 :class:`Status`.
      stats: dict of [B] arrays — ``apf_steps``, ``escapes``, ``astar_nodes``, ``rrt_iterations``,
        ``joint_path_length`` (rad), ``ee_path_length`` (m), ``execution_time`` (s),
        ``planning_time`` (s), ``stage`` (which stage solved it: 0 APF, 1 APF+A*, 2 IRRT, 3 the RRT-Connect fallback, -1 none),
        ``margin`` (m, the clearance its path keeps: the call's margin unless an endpoint was closer).
    """

    path: Array
    n_waypoints: Array
    success: Array
    status: Array
    stats: dict[str, Any]
