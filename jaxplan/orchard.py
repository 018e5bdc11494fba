"""Procedural orchard scenes: one tree in front of the arm at a requested obstacle ratio.

Layout (world = arm base frame, z up, metres). The arm base is at the origin and rides on a
platform: the ground plane is :data:`GROUND_Z` = -0.6 m. A trunk (capsule) stands at x ≈ 0.75–0.9 m
in front of the arm; branches (capsules) grow from it; fruit hang from branches and twigs; foliage
(ellipsoids or sphere clusters, by family) fills the canopy box :data:`CANOPY` until the occupied
volume fraction of that box equals the requested ``obstacle_ratio`` (the paper's Fig. 16 uses 0.15,
0.25 and 0.35). The five fruit families are those of the paper's Table 3 (:data:`FRUIT_FAMILIES`).

Guarantees of every generated scene:

* ``n_targets`` pick targets (``scene.target``, *not* obstacles) lie at
  :data:`REACH` = 0.45–0.80 m from the UR5 shoulder (inside its 0.35–0.85 m band).
* Each target has a free approach corridor: the solid cylinder of radius :data:`CORRIDOR_RADIUS`
  from the target's centre towards the shoulder over :data:`CORRIDOR_LENGTH`; obstacles that cut it
  are shrunk (foliage), trimmed from the tip (branches, twigs) or removed (fruit). Ellipsoids are
  cleared with :func:`jaxplan.geometry.point_ellipsoid`'s lower bound, so the JAX clearance sees
  the corridor free too (``info["approach"]`` holds the unit directions).
* No obstacle overlaps a target fruit, and nothing intersects the keep-out sphere of radius
  :data:`KEEP_OUT_RADIUS` around the base (start poses near home stay free).

Only the host (numpy, ``default_rng(seed)``) builds scenes; the result is deterministic in ``seed``.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import geometry
from .compiling import jit
from .errors import ConfigError
from .scene import KINDS, Scene, as_primitives, from_primitives

Array = jax.Array

__all__ = [
    "CANOPY", "CORRIDOR_LENGTH", "CORRIDOR_RADIUS", "FRUIT_FAMILIES", "FruitFamily", "GROUND_Z",
    "KEEP_OUT_RADIUS", "RATIO_RANGE", "REACH", "SHOULDER", "measure_obstacle_ratio", "orchard",
]

GROUND_Z = -0.6  # m: ground plane; the arm's base rides on a 0.6 m platform
SHOULDER = np.array([0.0, 0.0, 0.089159])  # m: UR5 shoulder (joint 2) at home, from arms.UR5_DH
CANOPY = ((0.40, -0.60, -0.30), (1.20, 0.60, 0.90))  # m: (lo_xyz, hi_xyz), region of obstacle_ratio
KEEP_OUT_RADIUS = 0.35  # m: nothing intersects this sphere about the base (start poses near home)
CORRIDOR_RADIUS = 0.07  # m: approach cylinder radius (gripper 0.035 m + margin)
CORRIDOR_LENGTH = 0.25  # m: approach cylinder length from the target towards the shoulder
REACH = (0.45, 0.80)  # m: target distance from the shoulder
RATIO_RANGE = (0.0, 0.6)  # allowed obstacle_ratio
_TOL = (0.001, 0.002)  # generator's own ratio band (below, above) on its fixed sample set; tests allow ±0.02
_MARGIN = 0.005  # m: extra clearance kept from corridors and keep-out
_STEP = 0.01  # m: sample spacing along segments for the conservative clipping tests


class FruitFamily(NamedTuple):
    """Parameters of one fruit family (paper Table 3). Lengths in m."""

    fruit_radius: float  # radius of one fruit (banana: finger capsule radius)
    cluster_size: tuple[int, int]  # fruit per cluster, min..max (banana: fingers per hand)
    arrangement: str  # "single" (1–2 on stems), "cluster" (tight ball), "bunch" (hanging hands)
    spread: float  # cluster radius (banana: finger-ring radius about the stalk)
    n_clusters: int  # obstacle clusters on the tree (targets come on top)
    foliage: str  # "clump" (round ellipsoids), "elongated" (along branches), "leaf" (large blades), "spheres"
    foliage_size: tuple[float, float]  # major semi-axis (spheres: sphere radius) range
    aspect: float  # major/minor semi-axis ratio, ≤ 3 so point_ellipsoid's lower bound stays useful
    n_branches: int
    branch_elevation: tuple[float, float]  # deg above horizontal
    trunk_radius: float
    description: str


FRUIT_FAMILIES: dict[str, FruitFamily] = {
    "apple": FruitFamily(0.040, (1, 2), "single", 0.09, 22, "clump", (0.07, 0.16), 1.8, 9, (5, 40), 0.07,
                         "fruit Ø 8 cm, singles or pairs on short stems below branches; rounded leaf clumps"),
    "peach": FruitFamily(0.035, (1, 1), "single", 0.08, 26, "elongated", (0.10, 0.22), 2.5, 7, (30, 60), 0.06,
                         "fruit Ø 7 cm, singles; open vase tree (steep branches), narrow clumps along branches"),
    "apricot": FruitFamily(0.025, (2, 4), "cluster", 0.06, 18, "clump", (0.05, 0.12), 1.5, 10, (5, 40), 0.06,
                           "fruit Ø 5 cm in clusters of 2–4; small round clumps"),
    "banana": FruitFamily(0.018, (6, 8), "bunch", 0.045, 3, "leaf", (0.14, 0.28), 3.0, 6, (15, 50), 0.11,
                          "fingers Ø 3.6 cm × 10 cm in hands of 6–8 around a hanging stalk (4–6 hands); thick "
                          "pseudostem, midribs from the crown, large leaf blades; target = front finger of the top hand"),
    "lychee": FruitFamily(0.015, (6, 12), "cluster", 0.045, 16, "spheres", (0.045, 0.085), 1.0, 11, (5, 35), 0.06,
                          "fruit Ø 3 cm in tight clusters of 6–12; dense small-leaved foliage as sphere clusters"),
}


# ---------------------------------------------------------------------------------------------
# Host geometry helpers (numpy, float64).


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _frame(x_axis: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
    """[3, 3] rotation whose first column is ``x_axis``; roll about it random when ``rng`` given."""
    x = _unit(np.asarray(x_axis, float))
    h = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = _unit(np.cross(h, x))
    z = np.cross(x, y)
    if rng is not None:
        a = rng.uniform(0, 2 * np.pi)
        y, z = np.cos(a) * y + np.sin(a) * z, -np.sin(a) * y + np.cos(a) * z
    return np.stack([x, y, z], -1)


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(ab @ ab, 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


class _Zones:
    """The regions kept free: target fruit, their corridors (solid cylinders), the base keep-out sphere."""

    def __init__(self, targets: np.ndarray, approach: np.ndarray, target_radius: float):
        self.p, self.u, self.rt = targets.reshape(-1, 3), approach.reshape(-1, 3), target_radius
        t = np.arange(0.0, CORRIDOR_LENGTH + 1e-9, _STEP)
        axis = (self.p[:, None] + t[None, :, None] * self.u[:, None]).reshape(-1, 3)
        # Points and required distances for the ellipsoid test: corridor axes, target centres, base.
        self.pts = np.concatenate([axis, self.p, np.zeros((1, 3))])
        self.need = _MARGIN + np.concatenate(
            [np.full(len(axis), CORRIDOR_RADIUS + 0.5 * _STEP), np.full(len(self.p), target_radius), [KEEP_OUT_RADIUS]])

    def dist(self, q: np.ndarray) -> np.ndarray:
        """[M] exact distance from points q [M, 3] to the union of zones (negative inside)."""
        d = np.linalg.norm(q, axis=-1) - KEEP_OUT_RADIUS
        for p, u in zip(self.p, self.u):
            d = np.minimum(d, np.linalg.norm(q - p, axis=-1) - self.rt)  # the target fruit itself
            v = q - p
            t = v @ u
            dr = np.linalg.norm(v - t[:, None] * u, axis=-1) - CORRIDOR_RADIUS
            dz = np.abs(t - CORRIDOR_LENGTH / 2) - CORRIDOR_LENGTH / 2
            out = np.hypot(np.maximum(dr, 0), np.maximum(dz, 0)) + np.minimum(np.maximum(dr, dz), 0)
            d = np.minimum(d, out)
        return d

    def clip(self, kind: str, prim: list, shrinkable: bool) -> list | None:
        """Shrinks / trims / drops a primitive so it keeps ``_MARGIN`` from every zone."""
        if kind == "sphere":
            c, r = prim
            d = float(self.dist(c[None])[0]) - _MARGIN
            if d >= r:
                return prim
            return [c, d] if shrinkable and d >= 0.5 * r else None
        if kind == "capsule":
            a, b, r = prim
            n = max(2, int(np.ceil(np.linalg.norm(b - a) / _STEP)) + 1)
            s = np.linspace(0.0, 1.0, n)
            ok = self.dist(a + s[:, None] * (b - a)) >= r + _MARGIN + 0.5 * np.linalg.norm(b - a) / (n - 1)
            if ok.all():
                return prim
            i = int(np.argmin(ok))
            if not shrinkable or i < 2 or s[i - 1] * np.linalg.norm(b - a) < 0.05:
                return None
            return [a, a + s[i - 1] * (b - a), r]  # branch trimmed back to before the zone
        c, R, radii = prim  # ellipsoid: lower bound (s - f)·a_min of the scaled one must clear the zones
        s = np.linalg.norm(((self.pts - c) @ R) / radii, axis=-1)
        f = min(1.0, float(np.min(s - self.need / radii.min())))
        if f >= 1.0:
            return prim
        return [c, R, radii * f] if shrinkable and f >= 0.5 else None


class _Occupancy:
    """Incremental Monte-Carlo occupancy of the canopy on a fixed, x-sorted sample set."""

    def __init__(self, region, n: int, seed: int):
        self.pts = _sample(region, n, seed)
        self.pts = self.pts[np.argsort(self.pts[:, 0])]
        self.count = np.zeros(n, np.int32)

    def inside(self, kind: str, prim: list) -> np.ndarray:
        """Indices of samples inside one primitive (exact tests)."""
        if kind == "sphere":
            lo, hi = prim[0] - prim[1], prim[0] + prim[1]
        elif kind == "capsule":
            lo, hi = np.minimum(prim[0], prim[1]) - prim[2], np.maximum(prim[0], prim[1]) + prim[2]
        else:
            ext = np.abs(prim[1]) @ prim[2]  # axis-aligned half extents of the ellipsoid
            lo, hi = prim[0] - ext, prim[0] + ext
        i0, i1 = np.searchsorted(self.pts[:, 0], [lo[0], hi[0]])
        q = self.pts[i0:i1]
        idx = np.nonzero(np.all((q[:, 1:] >= lo[1:]) & (q[:, 1:] <= hi[1:]), -1))[0]
        q = q[idx]
        if kind == "sphere":
            m = np.sum((q - prim[0]) ** 2, -1) <= prim[1] ** 2
        elif kind == "capsule":
            m = _seg_dist(q, prim[0], prim[1]) <= prim[2]
        else:
            m = np.sum((((q - prim[0]) @ prim[1]) / prim[2]) ** 2, -1) <= 1.0
        return i0 + idx[m]

    @property
    def ratio(self) -> float:
        return float(np.mean(self.count > 0))


def _sample(region, n: int, seed: int) -> np.ndarray:
    lo, hi = (np.asarray(x, float) for x in region)
    return np.random.default_rng(seed).uniform(lo, hi, (n, 3))


# ---------------------------------------------------------------------------------------------
# Tree structure.


def _cluster(rng: np.random.Generator, fam: FruitFamily, C: np.ndarray, u: np.ndarray):
    """Fruit of one cluster with its front fruit centred at C, facing the horizontal direction u.

    Returns:
      ``(fruit, hang, stalk)``: fruit = list of ``(kind, prim)``, the front fruit first; hang = [3]
      point the cluster hangs from; stalk = banana stalk capsule or None.
    """
    r, uh = fam.fruit_radius, _unit(np.array([u[0], u[1], 0.0]))
    w = np.array([-uh[1], uh[0], 0.0])
    fruit: list = [] if fam.arrangement == "bunch" else [("sphere", [C, r])]
    stalk = None
    if fam.arrangement == "single":
        for j in range(1, rng.integers(fam.cluster_size[0], fam.cluster_size[1] + 1)):
            off = (2 * r + 0.01) * ((j + 1) // 2) * (1 if j % 2 else -1)
            fruit.append(("sphere", [C + off * w + [0, 0, rng.uniform(-0.01, 0.01)], r]))
        hang = C + [0, 0, r + 0.03]
    elif fam.arrangement == "cluster":
        mid = C - 0.8 * fam.spread * uh
        k, tries = rng.integers(fam.cluster_size[0], fam.cluster_size[1] + 1), 0
        while len(fruit) < k and tries < 300:
            tries += 1
            p = mid + rng.uniform(-fam.spread, fam.spread, 3)
            if np.linalg.norm(p - mid) <= fam.spread and all(np.linalg.norm(p - f[1][0]) >= 2 * r + 0.006 for f in fruit):
                fruit.append(("sphere", [p, r]))
        hang = mid + [0, 0, fam.spread + r + 0.02]
    else:  # bunch: hands of fingers (capsules) in rings about a hanging stalk; first = front top finger at C
        axis_xy = C - fam.spread * uh
        n_hands, m = rng.integers(4, 7), rng.integers(fam.cluster_size[0], fam.cluster_size[1] + 1)
        phi0 = math.atan2(uh[1], uh[0])
        for j in range(n_hands):
            for i in range(m):
                th = phi0 + 2 * np.pi * i / m + 0.3 * j
                radial = np.array([np.cos(th), np.sin(th), 0.0])
                c = axis_xy + fam.spread * radial - [0, 0, 0.075 * j]
                d = _unit(0.45 * radial + [0, 0, 0.9])
                fruit.append(("capsule", [c - 0.05 * d, c + 0.05 * d, r]))
        hang = axis_xy + [0, 0, 0.09]
        stalk = [hang, axis_xy - [0, 0, 0.075 * n_hands], 0.02]
    return fruit, hang, stalk


def _tree(rng: np.random.Generator, fam: FruitFamily):
    """Trunk ``[a, b, r]`` and branches (list of ``[a, b, r]``)."""
    xt, yt, z_top = rng.uniform(0.75, 0.9), rng.uniform(-0.1, 0.1), rng.uniform(0.7, 0.9)
    trunk = [np.array([xt, yt, GROUND_Z]), np.array([xt, yt, z_top]), fam.trunk_radius]
    branches = []
    for z0 in np.sort(rng.uniform(-0.2, z_top - 0.15, fam.n_branches)):
        if fam.arrangement == "bunch":
            z0 = z_top - 0.05  # banana midribs leave the crown
        az, el = rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(*fam.branch_elevation))
        d = np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
        a = np.array([xt, yt, z0])
        branches.append([a, a + rng.uniform(0.35, 0.6) * d, rng.uniform(0.018, 0.035)])
    return trunk, branches


def _targets(rng: np.random.Generator, n: int, trunk: list):
    """n target centres [n, 3] in reach, with corridors clear of the trunk; unit approach dirs [n, 3]."""
    xt = trunk[0][0]
    out: list[np.ndarray] = []
    for _ in range(20000):
        if len(out) == n:
            break
        p = rng.uniform([0.45, -0.45, -0.15], [xt - 0.12, 0.45, 0.65])
        d = np.linalg.norm(p - SHOULDER)
        if not REACH[0] <= d <= REACH[1] or any(np.linalg.norm(p - q) < 0.18 for q in out):
            continue
        u = (SHOULDER - p) / d
        axis = p + np.linspace(0, CORRIDOR_LENGTH, 26)[:, None] * u
        if np.min(_seg_dist(axis, trunk[0], trunk[1])) > CORRIDOR_RADIUS + trunk[2] + 0.02:
            out.append(p)
    if len(out) < n:
        raise ConfigError(f"could not place n_targets={n} reachable targets; allowed: fewer targets")
    P = np.asarray(out).reshape(-1, 3)
    return P, _unit(SHOULDER - P) if n else np.zeros((0, 3))


def _foliage(rng: np.random.Generator, fam: FruitFamily, branches: list) -> list:
    """One foliage blob: list of ``(kind, prim)`` (one ellipsoid, or a few spheres)."""
    lo, hi = (np.asarray(x) for x in CANOPY)
    br = branches[rng.integers(len(branches))] if branches else None
    if br is not None and rng.uniform() < 0.75:
        c = br[0] + rng.uniform(0.3, 1.0) * (br[1] - br[0]) + rng.normal(0, 0.08, 3)
    else:
        c = rng.uniform(lo, hi)
    c = np.clip(c, lo, hi)
    a = rng.uniform(*fam.foliage_size)
    if fam.foliage == "spheres":
        k = rng.integers(4, 9)
        return [("sphere", [c + rng.normal(0, 0.6 * a, 3), a * rng.uniform(0.7, 1.0)]) for _ in range(k)]
    if fam.foliage == "clump":
        radii = a * np.array([1.0, rng.uniform(1 / fam.aspect, 1), rng.uniform(1 / fam.aspect, 1)])
        R = _frame(rng.normal(size=3), rng)
    else:  # elongated / leaf: major axis along a branch (or random when bare)
        d = (br[1] - br[0]) if br is not None else rng.normal(size=3)
        d = d + rng.normal(0, 0.3, 3) * np.linalg.norm(d)
        radii = a * np.array([1.0, rng.uniform(1.0, 1.5) / fam.aspect, 1.0 / fam.aspect])
        R = _frame(d, None if fam.foliage == "leaf" else rng)
    return [("ellipsoid", [c, R, radii])]


def _scaled(blob: list, g: float) -> list:
    return [(k, [p[0], p[1] * g] if k == "sphere" else [p[0], p[1], p[2] * g]) for k, p in blob]


def _structure(rng, fam: FruitFamily, trunk: list, branches: list, P: np.ndarray, U: np.ndarray) -> list:
    """Trunk, branches, twigs/stalks, fruit as ``(part, kind, prim)``, in thinning order (fruit last)."""
    parts = [("trunk", "capsule", trunk)] + [("branch", "capsule", b) for b in branches]
    twigs, fruit = [], []
    for p, u in zip(P, U):  # target clusters: front fruit = target (not an obstacle), twig from the trunk
        f, hang, stalk = _cluster(rng, fam, p, u)
        fruit += [("fruit", k, pr) for k, pr in f[1:]]
        a = np.array([trunk[0][0], trunk[0][1], min(hang[2] - 0.05, trunk[1][2])])
        twigs += [("twig", "capsule", [a, hang, 0.02 if stalk else 0.012])] + ([("twig", "capsule", stalk)] if stalk else [])
    for _ in range(fam.n_clusters):  # obstacle clusters hanging under random branch points
        br = branches[rng.integers(len(branches))]
        anchor = br[0] + rng.uniform(0.3, 1.0) * (br[1] - br[0]) - [0, 0, br[2]]
        f, hang, stalk = _cluster(rng, fam, np.zeros(3), _unit(np.append(rng.normal(size=2), 0.0)))
        sh = anchor - hang
        fruit += [("fruit", k, [pr[0] + sh, pr[1]] if k == "sphere" else [pr[0] + sh, pr[1] + sh, pr[2]]) for k, pr in f]
        twigs += [("twig", "capsule", [stalk[0] + sh, stalk[1] + sh, stalk[2]])] if stalk else []
    return parts + twigs + fruit


def _fill(rng, fam: FruitFamily, parts: list, zones: _Zones, ratio: float, occ: _Occupancy, max_foliage: int):
    """Thins the structure or adds clipped foliage blobs (in place) until the sample ratio is in band.

    Returns:
      ``(occupied samples, number of samples)``.
    """
    covered = [occ.inside(k, pr) for _, k, pr in parts]
    for idx in covered:
        occ.count[idx] += 1
    while parts and occ.ratio > ratio + _TOL[1]:  # very low ratios: drop fruit, twigs, branches, trunk
        parts.pop()
        occ.count[covered.pop()] -= 1
    occupied, N = occ.count > 0, len(occ.count)
    n_occ, lo, hi = int(occupied.sum()), (ratio - _TOL[0]) * N, (ratio + _TOL[1]) * N
    limbs = [pr for t, _, pr in parts if t in ("branch", "twig")]

    def new_points(b: list) -> np.ndarray:
        idx = np.unique(np.concatenate([occ.inside(k, pr) for k, pr in b] + [np.zeros(0, np.int64)]))
        return idx[~occupied[idx]]

    for _ in range(max_foliage):
        if n_occ >= lo:
            break
        blob = [(k, c) for k, pr in _foliage(rng, fam, limbs) if (c := zones.clip(k, pr, True)) is not None]
        new = new_points(blob)
        if n_occ + len(new) > hi:  # overshoot: scale the blob down by bisection into the band
            g_lo, g_hi = 0.0, 1.0
            for _ in range(30):
                g = 0.5 * (g_lo + g_hi)
                new = new_points(_scaled(blob, g))
                if lo <= n_occ + len(new) <= hi:
                    break
                g_lo, g_hi = (g_lo, g) if n_occ + len(new) > hi else (g, g_hi)
            blob = _scaled(blob, g)
        if len(new):
            occupied[new] = True
            n_occ += len(new)
            parts += [("foliage", k, pr) for k, pr in blob]
    return n_occ, N


# ---------------------------------------------------------------------------------------------
# Public API.


def orchard(
    seed: int = 0,
    obstacle_ratio: float = 0.25,
    fruit: str = "apple",
    *,
    n_targets: int = 5,
    n_measure: int = 100_000,
    measure_seed: int = 0,
    max_foliage: int = 4000,
    return_info: bool = False,
) -> Scene | tuple[Scene, dict[str, Any]]:
    """Generates one tree in front of the arm at a requested obstacle ratio (paper Fig. 16, Table 3).

    Build order: trunk and branches; ``n_targets`` target fruit (each with its cluster and a twig
    from the trunk); obstacle fruit clusters hung under random branch points; clipping of everything
    against the approach corridors and the keep-out sphere; then foliage blobs, each clipped, added
    until the occupied fraction of :data:`CANOPY` on a fixed sample set (``n_measure`` points,
    ``measure_seed``) is within −0.001/+0.002 of the request; the blob that would overshoot is scaled down by
    bisection. When the bare structure already exceeds the request, obstacle fruit, then twigs, then
    branches, then the trunk are removed (``obstacle_ratio=0`` gives an empty canopy).

    Args:
      seed: generator seed (``numpy.random.default_rng(seed)``).
      obstacle_ratio: occupied volume fraction of :data:`CANOPY`, in [0, 0.6].
      fruit: a key of :data:`FRUIT_FAMILIES`.
      n_targets: number of pick targets, 0..12 (target radius = the family's fruit radius, m).
      n_measure, measure_seed: the generator's Monte-Carlo sample set;
        ``measure_obstacle_ratio(scene, n_samples=n_measure, seed=measure_seed)`` reproduces
        ``info["obstacle_ratio"]``.
      max_foliage: cap on foliage blobs (the ratio may fall short only if reached).
      return_info: also return the info dict.

    Returns:
      The :class:`Scene` (spheres: fruit and sphere foliage; capsules: trunk, branches, twigs,
      banana fingers and stalks; ellipsoids: foliage; ground at :data:`GROUND_Z`), and with
      ``return_info`` a dict: ``obstacle_ratio``, ``requested_ratio``, ``canopy``, ``counts`` (by
      part: trunk, branch, twig, fruit, foliage, target), ``primitives`` (by Scene kind),
      ``approach`` [T, 3] unit directions target → shoulder, ``family``, ``seed``, ``ground_z``,
      ``keep_out_radius``, ``corridor`` (radius, length), ``trunk_xy``.

    Raises:
      ConfigError: obstacle_ratio not finite or outside [0, 0.6]; unknown fruit; bad n_targets.

    Example:
      >>> scene, info = orchard(seed=0, obstacle_ratio=0.25, fruit="apple", return_info=True)
    """
    try:
        ratio = float(obstacle_ratio)
    except (TypeError, ValueError):
        raise ConfigError(f"obstacle_ratio must be a number in {list(RATIO_RANGE)}, got {obstacle_ratio!r}") from None
    if not math.isfinite(ratio) or not RATIO_RANGE[0] <= ratio <= RATIO_RANGE[1]:
        raise ConfigError(f"obstacle_ratio must be finite and in {list(RATIO_RANGE)}, got {obstacle_ratio!r}")
    if fruit not in FRUIT_FAMILIES:
        raise ConfigError(f"unknown fruit {fruit!r}; allowed: {sorted(FRUIT_FAMILIES)}")
    for name, v, hi in (("n_targets", n_targets, 12), ("seed", seed, None)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0 or (hi is not None and v > hi):
            raise ConfigError(f"{name} must be an int {'in [0, %d]' % hi if hi else '>= 0'}, got {v!r}")
    fam = FRUIT_FAMILIES[fruit]
    rng = np.random.default_rng(int(seed))

    trunk, branches = _tree(rng, fam)
    P, U = _targets(rng, int(n_targets), trunk)
    zones = _Zones(P, U, fam.fruit_radius)
    parts = [(t, k, c) for t, k, pr in _structure(rng, fam, trunk, branches, P, U)
             if (c := zones.clip(k, pr, t in ("branch", "twig"))) is not None]
    n_occ, N = _fill(rng, fam, parts, zones, ratio, _Occupancy(CANOPY, n_measure, measure_seed), max_foliage)

    def cols(kind: str, n: int):
        prims = [pr for _, k, pr in parts if k == kind]
        return tuple(np.asarray([pr[i] for pr in prims]) for i in range(n)) if prims else None

    scene = from_primitives(spheres=cols("sphere", 2), capsules=cols("capsule", 3), ellipsoids=cols("ellipsoid", 3),
                            ground_z=GROUND_Z, targets=(P, np.full(len(P), fam.fruit_radius)) if len(P) else None)
    if not return_info:
        return scene
    counts = {t: sum(1 for p in parts if p[0] == t) for t in ("trunk", "branch", "twig", "fruit", "foliage")}
    info = dict(obstacle_ratio=n_occ / N, requested_ratio=ratio, canopy=CANOPY, counts=dict(counts, target=len(P)),
                primitives={k: scene.count(k) for k in KINDS}, approach=U, family=fruit, seed=int(seed),
                ground_z=GROUND_Z, keep_out_radius=KEEP_OUT_RADIUS, corridor=(CORRIDOR_RADIUS, CORRIDOR_LENGTH),
                trunk_xy=(float(trunk[0][0]), float(trunk[0][1])))
    return scene, info


def _bucket(n: int) -> int:
    """Next power of two ≥ n (≥ 1): padded sizes, so similar scenes share one compilation."""
    return 1 << max(0, int(n) - 1).bit_length()


def _bounds(kind: str, p: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds [M, 3] of the primitives of one kind."""
    if kind == "sphere":
        ext, c = np.repeat(p["radius"][:, None], 3, 1), p["center"]
    elif kind == "capsule":
        c, ext = 0.5 * (p["a"] + p["b"]), 0.5 * np.abs(p["b"] - p["a"]) + p["radius"][:, None]
    elif kind == "cylinder":
        R = np.abs(p["rot"])
        c = p["center"]
        ext = p["radius"][:, None] * (R[:, :, 0] + R[:, :, 1]) + p["half_length"][:, None] * R[:, :, 2]
    else:
        c = p["center"]
        ext = np.einsum("mij,mj->mi", np.abs(p["rot"]), p["half" if kind == "box" else "radii"])
    return c - ext, c + ext


@jit
def _occupied(pts: Array, prims: dict[str, dict[str, Array]]) -> Array:
    """[G, C, 3] points of G cells, per-cell gathered primitives [G, K, ...] -> [G, C] bool occupied."""

    def cell(args) -> Array:
        p, pr = args
        q = p[:, None, :]  # [C, 1, 3] against [1, K, ...]
        occ = jnp.zeros(p.shape[0], bool)
        for kind, f in pr.items():
            g = {k: v[None] for k, v in f.items()}
            if kind == "sphere":
                d = geometry.point_sphere(q, g["center"], g["radius"])
            elif kind == "capsule":
                d = geometry.point_capsule(q, g["a"], g["b"], g["radius"])
            elif kind == "box":
                d = geometry.point_box(q, g["center"], g["rot"], g["half"])
            elif kind == "cylinder":
                d = geometry.point_cylinder(q, g["center"], g["rot"], g["radius"], g["half_length"])
            else:  # exact inside test (point_ellipsoid is a lower bound): ‖Rᵀ(p − c)/radii‖ ≤ 1
                local = jnp.einsum("...ji,...j->...i", g["rot"], q - g["center"]) / g["radii"]
                d = jnp.sum(jnp.square(local), -1) - 1.0
            occ = occ | jnp.any((d <= 0) & g["valid"], -1)
        return occ

    return jax.lax.map(cell, (pts, prims))


def measure_obstacle_ratio(scene: Scene, region=CANOPY, n_samples: int = 200_000, seed: int = 0) -> float:
    """Monte-Carlo occupied volume fraction of an axis-aligned box (the paper's obstacle ratio, Fig. 16).

    A sample point is occupied when its signed distance to any obstacle (ground excluded) is ≤ 0,
    by the exact kernels of :mod:`jaxplan.geometry`; ellipsoids use the exact inside test
    ``‖Rᵀ(p − c)/radii‖ ≤ 1`` (:func:`~jaxplan.geometry.point_ellipsoid` is only a lower bound).
    For speed the box is cut into 4×4×4 cells and each cell's points are tested only against the
    primitives whose bounds touch the cell (exact: the others cannot contain its points).
    Standard error ≈ √(r(1 − r)/n): 0.001 at r = 0.25, n = 200 000.

    Args:
      scene: unbatched scene.
      region: ``(lo_xyz, hi_xyz)`` box, m (default :data:`CANOPY`).
      n_samples: number of uniform samples (``numpy.random.default_rng(seed)``).
      seed: sample seed.

    Returns:
      Occupied fraction in [0, 1].

    Raises:
      ConfigError: malformed region or n_samples < 1.
    """
    try:
        lo, hi = (np.asarray(x, float).reshape(-1) for x in region)
    except (TypeError, ValueError):
        raise ConfigError(f"region must be (lo_xyz, hi_xyz), got {region!r}") from None
    if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(lo) & np.isfinite(hi) & (lo < hi)):
        raise ConfigError(f"region must be (lo_xyz, hi_xyz) with finite lo < hi, got {region!r}")
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
        raise ConfigError(f"n_samples must be an int >= 1, got {n_samples!r}")
    n, grid = int(n_samples), np.array([4, 4, 4])
    pts = _sample((lo, hi), n, seed)
    cid = np.ravel_multi_index(tuple(np.clip(((pts - lo) / (hi - lo) * grid).astype(int), 0, grid - 1).T), grid)
    G = int(np.prod(grid))
    counts = np.bincount(cid, minlength=G)
    order = np.argsort(cid, kind="stable")
    slot = np.arange(n) - np.repeat(np.cumsum(counts) - counts, counts)
    P = np.full((G, _bucket(counts.max()), 3), 1e3)  # padding points lie far outside every obstacle
    P[cid[order], slot] = pts[order]
    ijk = np.stack(np.unravel_index(np.arange(G), grid), -1)
    cell_lo, cell_hi = lo + ijk * (hi - lo) / grid, lo + (ijk + 1) * (hi - lo) / grid
    prims = {}
    for kind, p in as_primitives(scene).items():
        if kind in ("target", "ground") or len(next(iter(p.values()))) == 0:
            continue
        blo, bhi = _bounds(kind, p)
        touch = np.all((blo[None] <= cell_hi[:, None]) & (bhi[None] >= cell_lo[:, None]), -1)  # [G, M]
        K = int(touch.sum(1).max())
        if K == 0:
            continue
        touch = np.pad(touch, ((0, 0), (0, max(0, _bucket(K) - touch.shape[1]))))  # enough columns for K slots
        idx = np.argsort(~touch, axis=1, kind="stable")[:, : _bucket(K)]  # touching primitives first
        valid = np.take_along_axis(touch, idx, 1)
        idx = np.minimum(idx, len(p["center" if "center" in p else "a"]) - 1)
        prims[kind] = {k: jnp.asarray(v[idx], jnp.float32) for k, v in p.items()}
        prims[kind]["valid"] = jnp.asarray(valid)
    if not prims:
        return 0.0
    occ = np.asarray(_occupied(jnp.asarray(P, jnp.float32), prims))
    return float(occ[cid[order], slot].sum() / n)
