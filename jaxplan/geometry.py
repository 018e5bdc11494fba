"""Signed distances between the arm's spheres and the scene's primitives; clearance and free tests.

Each ``point_<kind>`` kernel returns the signed distance from points to a primitive (negative
inside), broadcasting over leading axes; a sphere's distance is that minus its radius. All are
exact except the ellipsoid, where the exact distance has no closed form: :func:`point_ellipsoid`
returns a *lower bound* (``(s − 1)·a_min`` outside, ``(s − 1)·a_max`` inside, with ``s`` the
ellipsoid-normalised radius), so a configuration free in JAX is free in MuJoCo (DESIGN §2).

The kernels are differentiable everywhere the distance is (norms use a safe square root, so the
gradient at a zero vector is 0, not NaN).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .kinematics import Arm, fk, sphere_centers
from .scene import Scene

Array = jax.Array

# Distance reported for padded (masked-out) primitives and pairs, m: far beyond any d0.
FAR = 1.0e3


def safe_norm(x: Array, axis: int = -1) -> Array:
    """Euclidean norm with a zero (not NaN) gradient at the origin."""
    sq = jnp.sum(x * x, axis=axis)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def point_sphere(p: Array, center: Array, radius: Array) -> Array:
    """p [..., 3]; center [..., 3]; radius [...] -> [...] signed distance, m."""
    return safe_norm(p - center) - radius


def point_capsule(p: Array, a: Array, b: Array, radius: Array) -> Array:
    """Signed distance to the capsule of segment a–b and ``radius``. Shapes broadcast, [..., 3]."""
    ab = b - a
    t = jnp.sum((p - a) * ab, -1) / jnp.maximum(jnp.sum(ab * ab, -1), 1e-12)
    t = jnp.clip(t, 0.0, 1.0)
    return safe_norm(p - (a + t[..., None] * ab)) - radius


def _to_local(p: Array, center: Array, rot: Array) -> Array:
    """World point(s) into a primitive's frame: ``Rᵀ (p − c)``."""
    return jnp.einsum("...ji,...j->...i", rot, p - center)


def point_box(p: Array, center: Array, rot: Array, half: Array) -> Array:
    """Signed distance to an oriented box (``rot`` [..., 3, 3] box→world, ``half`` [..., 3])."""
    d = jnp.abs(_to_local(p, center, rot)) - half
    outside = safe_norm(jnp.maximum(d, 0.0))
    inside = jnp.minimum(jnp.max(d, -1), 0.0)
    return outside + inside


def point_cylinder(p: Array, center: Array, rot: Array, radius: Array, half_length: Array) -> Array:
    """Signed distance to a solid cylinder with axis = local z, ``radius``, ``half_length``."""
    local = _to_local(p, center, rot)
    d = jnp.stack([safe_norm(local[..., :2]) - radius, jnp.abs(local[..., 2]) - half_length], -1)
    return safe_norm(jnp.maximum(d, 0.0)) + jnp.minimum(jnp.max(d, -1), 0.0)


def point_ellipsoid(p: Array, center: Array, rot: Array, radii: Array) -> Array:
    """A lower bound of the signed distance to an ellipsoid with semi-axes ``radii`` [..., 3].

    With ``s = ‖Rᵀ(p − c) / radii‖``, the map to the unit sphere scales lengths by between
    ``1/a_max`` and ``1/a_min``, so ``(s − 1)·a_min ≤ d`` outside and ``(s − 1)·a_max ≤ d`` inside.
    Exact for spheres; conservative (never larger than the true distance) otherwise.
    """
    s = safe_norm(_to_local(p, center, rot) / radii)
    return jnp.where(s >= 1.0, (s - 1.0) * jnp.min(radii, -1), (s - 1.0) * jnp.max(radii, -1))


def point_ground(p: Array, ground_z: Array) -> Array:
    """Signed distance to the half-space ``z <= ground_z``."""
    return p[..., 2] - ground_z


def n_obstacle_slots(scene: Scene) -> int:
    """Number of columns of :func:`obstacle_distances`: every padded primitive slot, plus the ground."""
    return (
        scene.sphere_mask.shape[-1]
        + scene.capsule_mask.shape[-1]
        + scene.box_mask.shape[-1]
        + scene.cylinder_mask.shape[-1]
        + scene.ellipsoid_mask.shape[-1]
        + 1
    )


def obstacle_distances(scene: Scene, centers: Array, radii: Array) -> Array:
    """Signed distances from spheres to every obstacle slot of an unbatched scene.

    Args:
      scene: unbatched scene.
      centers: [..., S, 3] sphere centres, m.
      radii: [S] sphere radii, m.

    Returns:
      [..., S, K] with K = :func:`n_obstacle_slots`, columns ordered sphere, capsule, box,
      cylinder, ellipsoid slots, then the ground; masked slots read :data:`FAR`.
    """
    p = centers[..., :, None, :]  # [..., S, 1, 3]
    lead = (1,) * (p.ndim - 2)

    def lift(x: Array) -> Array:  # [N, ...] -> [1.., 1, N, ...] aligned with p (no implicit rank promotion)
        return x.reshape(lead + x.shape)

    scene = jax.tree.map(lift, scene)
    cols = [
        (point_sphere(p, scene.sphere_center, scene.sphere_radius), scene.sphere_mask),
        (point_capsule(p, scene.capsule_a, scene.capsule_b, scene.capsule_radius), scene.capsule_mask),
        (point_box(p, scene.box_center, scene.box_rot, scene.box_half), scene.box_mask),
        (
            point_cylinder(p, scene.cylinder_center, scene.cylinder_rot, scene.cylinder_radius, scene.cylinder_half_length),
            scene.cylinder_mask,
        ),
        (point_ellipsoid(p, scene.ellipsoid_center, scene.ellipsoid_rot, scene.ellipsoid_radii), scene.ellipsoid_mask),
        (point_ground(p, scene.ground_z[..., None]), scene.has_ground[..., None]),
    ]
    d = jnp.concatenate([jnp.where(m, dist, FAR) for dist, m in cols], axis=-1)
    return d - radii.reshape((1,) * (d.ndim - 2) + radii.shape + (1,))


def self_distances(arm: Arm, centers: Array) -> Array:
    """[..., P] signed distances of the arm's self-collision sphere pairs (``arm.self_pair``)."""
    if arm.self_pair.shape[0] == 0:
        return jnp.full(centers.shape[:-2] + (1,), FAR, centers.dtype)
    i, j = arm.self_pair[:, 0], arm.self_pair[:, 1]
    ci, cj = jnp.take(centers, i, axis=-2), jnp.take(centers, j, axis=-2)
    r = arm.sphere_radius[i] + arm.sphere_radius[j]
    return safe_norm(ci - cj) - r.reshape((1,) * (ci.ndim - 2) + r.shape)


def sphere_clearance(arm: Arm, scene: Scene, q: Array) -> Array:
    """[..., S] distance from each arm sphere to its nearest obstacle, m (self-collision excluded)."""
    c = sphere_centers(arm, q)
    return jnp.min(obstacle_distances(scene, c, arm.sphere_radius.astype(c.dtype)), axis=-1)


def link_clearance(arm: Arm, scene: Scene, q: Array, frames: Array | None = None) -> Array:
    """Per-link obstacle distance ``d(C_i, C_obs)`` of eq. 7–8 / 11: link i's body to its nearest obstacle.

    Args:
      q: [..., n] rad.
      frames: optional precomputed ``fk(arm, q)``.

    Returns:
      [..., n + 1] m, index 0 = base, i = link i (links without spheres read :data:`FAR`).
    """
    if frames is None:
        frames = fk(arm, q)
    c = sphere_centers(arm, q, frames)
    d = jnp.min(obstacle_distances(scene, c, arm.sphere_radius.astype(c.dtype)), axis=-1)  # [..., S]
    onehot = arm.sphere_link[:, None] == jnp.arange(arm.n_joints + 1)[None, :]  # [S, n+1]
    onehot = onehot.reshape((1,) * (d.ndim - 1) + onehot.shape)
    return jnp.min(jnp.where(onehot, d[..., :, None], FAR), axis=-2)


def clearance(arm: Arm, scene: Scene, q: Array) -> Array:
    """Minimum signed distance of the arm to the scene and to itself, m (< 0 = penetration).

    Args:
      arm: the arm. scene: unbatched scene (vmap for a batch of scenes).
      q: [..., n] rad.

    Returns:
      [...] m.

    Example:
      >>> d = jp.clearance(arm, scene, q)          # q [1000, 6] -> d [1000]
    """
    c = sphere_centers(arm, q)
    d_obs = jnp.min(obstacle_distances(scene, c, arm.sphere_radius.astype(c.dtype)), axis=(-2, -1))
    return jnp.minimum(d_obs, jnp.min(self_distances(arm, c), axis=-1))


def within_limits(arm: Arm, q: Array) -> Array:
    """[...] bool: every joint inside [lower, upper]."""
    lo, hi = (x.reshape((1,) * (q.ndim - 1) + x.shape) for x in (arm.lower, arm.upper))
    return jnp.all((q >= lo) & (q <= hi), axis=-1)


def is_free(arm: Arm, scene: Scene, q: Array, margin: Array | float = 0.0) -> Array:
    """[...] bool: inside joint limits, obstacle clearance ``> margin`` (m) and no self-contact.

    The margin guards against obstacles (whose pose and the arm's motion between checks are
    uncertain); self-collision is checked against 0, since some built-in link pairs of real arms sit
    a few millimetres apart in every pose (the UR5's wrists, MotionBenchMaker's base sphere).
    """
    c = sphere_centers(arm, q)
    d_obs = jnp.min(obstacle_distances(scene, c, arm.sphere_radius.astype(c.dtype)), axis=(-2, -1))
    d_self = jnp.min(self_distances(arm, c), axis=-1)
    return within_limits(arm, q) & (d_obs > margin) & (d_self > 0.0)
