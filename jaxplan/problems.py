"""Problem sets: collision-free start poses and IK goal configurations for fruit targets.

A picking problem is a start configuration (where the arm is after the last pick or at rest) and a
goal configuration whose tool point sits at a fruit target with the gripper along the approach
direction. :func:`orchard_problems` builds B of them for one scene: start poses are drawn around a
tucked "ready" posture that faces the tree, goals come from :func:`jaxplan.ik.ik` per target.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._checks import _check_key, as_float_array, check_count
from .compiling import jit
from .errors import InputError, UnreachableError
from .geometry import clearance
from .ik import ik
from .kinematics import Arm, reach_sphere, rot_z
from .scene import Scene, as_primitives

# Tucked posture of the UR5 (base yawed π so that q = 0 reaches along +x, towards the tree): the
# arm folded above its base, the gripper pointing down, inside the orchard's keep-out sphere.
READY = np.array([0.0, -2.3, 2.3, -1.6, -1.57, 0.0])


def orchard_arm() -> Arm:
    """The UR5 as the orchard scenes expect it: base at the origin, yawed π (q = 0 reaches along +x)."""
    from .arms import ur5

    return ur5(T_world_base=rot_z(np.pi))


class Problems(NamedTuple):
    """``q_start [B, n]``, ``q_goal [B, n]`` rad and ``target [B]`` (index of the scene target)."""

    q_start: np.ndarray
    q_goal: np.ndarray
    target: np.ndarray


# Arm and scene are arguments, not closed-over constants: a closure made XLA constant-fold the distance
# reduction of masked-out padded slots (8 s per call) and compiled anew for every scene.
_clearance = jit(clearance)


def random_starts(
    arm: Arm, scene: Scene, n: int, key: Any, *, center: np.ndarray = READY, spread: float = 0.6, margin: float = 0.03
) -> np.ndarray:
    """``n`` collision-free start configurations drawn uniformly within ``center ± spread`` rad.

    Raises:
      InputError: ``n`` not an int >= 1, ``key`` not a PRNG key, or fewer than ``n`` free samples
        among 64·n draws (the region is blocked).
    """
    n = check_count(n, "n", 1)
    _check_key(key)
    lo = np.maximum(np.asarray(arm.lower), center - spread)
    hi = np.minimum(np.asarray(arm.upper), center + spread)
    q = np.asarray(jax.random.uniform(jnp.asarray(key), (64 * n, arm.n_joints), minval=lo, maxval=hi))
    ok = np.asarray(_clearance(arm, scene, jnp.asarray(q, jnp.float32))) > margin
    if ok.sum() < n:
        raise InputError(f"only {int(ok.sum())} of {64 * n} start samples around {center.tolist()} are free; need {n}")
    return q[ok][:n]


def orchard_problems(
    arm: Arm,
    scene: Scene,
    n: int,
    *,
    key: Any,
    approach: np.ndarray | None = None,
    standoff: float = 0.0,
    margin: float = 0.01,
    n_seeds: int = 32,
) -> Problems:
    """``n`` picking problems in one scene: each scene target gets goals, starts are random.

    Goals: IK (:func:`jaxplan.ik.ik`) of every pick target of the scene, with ``approach`` [T, 3]
    (one direction per target, e.g. the orchard's ``info["approach"]``) or [3] (the same for every
    target; default: horizontal from the base), each with a few seeds so that different problems on
    the same fruit may use different arm postures. Targets without a collision-free goal are
    dropped. Problems cycle over the remaining targets.

    Raises:
      UnreachableError: no target of the scene has a collision-free IK solution.
      InputError: ``n`` not an int >= 1, ``key`` not a PRNG key, ``approach`` not finite or of
        neither shape [3] nor [T, 3], or the scene has no pick targets.
    """
    n = check_count(n, "n", 1)
    _check_key(key)
    targets = as_primitives(scene)["target"]["center"]
    T = len(targets)
    if T == 0:
        raise InputError("the scene has no pick targets (scene.target is empty)")
    if approach is not None:
        a = as_float_array(approach, "approach")
        if a.shape not in ((3,), (T, 3)):
            raise InputError(f"approach must have shape (3,) (one direction for every target) or ({T}, 3) (one per "
                             f"scene target), got shape {a.shape}")
        approach = np.broadcast_to(a, (T, 3))
    center, reach = reach_sphere(arm)
    dist = np.linalg.norm(targets - center, axis=-1)
    if np.all(dist > reach):  # cheap: no IK needed to say so
        raise UnreachableError(f"all {len(targets)} pick targets are out of reach: the nearest is {dist.min():.2f} m from the shoulder, "
                               f"the arm reaches {reach:.2f} m")
    k_goal, k_start = jax.random.split(jnp.asarray(key))
    n_var = 4  # goal variants per target, from different IK seeds
    fruit = np.repeat(targets, n_var, axis=0)
    app = None if approach is None else np.repeat(approach, n_var, axis=0)
    q_goal, ok = ik(arm, scene, fruit, key=k_goal, approach=app, standoff=standoff, q_near=np.tile(READY, (len(fruit), 1)),
                    n_seeds=n_seeds, margin=margin)
    q_goal, ok = np.asarray(q_goal), np.asarray(ok)
    tidx = np.repeat(np.arange(len(targets)), n_var)
    if not ok.any():
        raise UnreachableError(f"none of the scene's {len(targets)} targets has a collision-free IK solution (margin {margin} m)")
    q_goal, tidx = q_goal[ok], tidx[ok]
    pick = np.arange(n) % len(q_goal)
    starts = random_starts(arm, scene, n, k_start)
    return Problems(q_start=starts, q_goal=q_goal[pick], target=tidx[pick])
