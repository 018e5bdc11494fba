"""One-pass collision check: FK, sphere centres, obstacle and self-pair tests fused in one GPU kernel.

:func:`jaxplan.geometry.is_free` is a composition of array programs (FK, the centres, per-kind
distance tables, the self-pair rectangles) that XLA runs as several fusions, each writing its
result to memory for the next: on an H200 at 2²⁰ configurations the frames and centres alone took
31 % of the call (the optimisation log), and its throughput stays near 2.6·10⁸ configurations/s
while the arithmetic would allow several times that. :func:`is_free` here is the same test as one
Pallas kernel: each program holds a block of configurations, one per GPU thread, and every
intermediate — the chain of eq. 1–2's transforms, each sphere's centre, each test — lives in
registers; only the joint angles are read and one flag a configuration is written.

- The arm is baked into the kernel as constants (the joints' Rodrigues terms, eq. 2, the spheres'
  local centres and radii, the self pairs): products by the zeros of the fixed transforms vanish at
  trace time, so FK costs ~200 operations a configuration. The arm must therefore be concrete (not
  traced); the scene and the margin are data, so one compiled kernel serves every scene of the
  same capacities.
- The obstacle tests are the yes/no forms of :mod:`jaxplan.geometry`'s signed distances, without
  square roots where the sign of ``d − r − margin`` does not need one: a sphere or capsule is hit
  when the squared distance is within ``(R + r + margin)²``; a box (or cylinder) when the squared
  length of its per-axis excesses is within ``(r + margin)²`` (inside, every excess is ≤ 0); an
  ellipsoid when its normalised radius is within ``1 + (r + margin) / a_min`` (the lower bound that
  :func:`jaxplan.geometry.point_ellipsoid` returns); the ground when ``z − r <= z_ground + margin``.
  Self pairs: ``|c_i − c_j|² <= (r_i + r_j)²``, as :func:`jaxplan.geometry.self_contact`.
- On a GPU the kernel runs through Pallas' Triton backend; elsewhere it runs in Pallas' interpreter
  (the same kernel body as ordinary JAX operations: slow, for tests and for machines without a GPU).

It answers as :func:`jaxplan.geometry.is_free` does, up to float32 rounding within ~1 µm of a
contact (the tests compare the two away from that band, and with MuJoCo through the distances).
It is a yes/no test (no gradient: its inputs are cut from autodiff) of any batch of configurations
against one scene; under ``vmap`` (a scene and configurations per problem, as in the planner's
stages) Pallas adds a grid axis.

**Compile time.** XLA compiles the kernel once per launch shape in each program (grid, block):
18 times in a first ``plan_batch`` call of 4,096 problems. Two ways round that were measured on an
H100 (session 37) and dropped. A fixed grid of programs looping over blocks, with each row's scene
read by index, made one Triton call for every size. But it doubled Triton's ``TritonGPUCoalesce``
pass, whose time grows with the kernel's tensor loads (16 against 8), so each compile took ~1.9x as
long, and the first call took 342 s against 164 s. XLA's kernel cache file
(``xla_gpu_kernel_cache_file``) reuses kernels across compilations, but it served the per-size
kernels with wrong results (39.6 % of the problems solved against 92.3 %).
"""

from __future__ import annotations

import functools
import hashlib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._checks import check_clearance_margin, check_joint_angles
from .errors import InputError
from .kinematics import Arm, joint_rodrigues
from .scene import Scene

Array = jax.Array

#: Fewest configurations a call of :func:`jaxplan.geometry.is_free` sends through the kernel for an arm
#: with a ``collision_kernel``; smaller calls (a start/goal check, the host A*'s one row per problem)
#: run XLA's test, which costs them no more, and need no Triton kernel of their own to compile (on an
#: H200 each took ~3 s to compile; 4 of the planner's 9 call sites are such calls).
MIN_ROWS = 16

#: Most configurations a kernel program checks (one a GPU thread with 4 warps); a call of fewer
#: (a planner stage's few dozen rows a problem) takes the power of two that holds them, at least 16.
BLOCK = 128

# Fields of each kind's obstacle table (:func:`obstacle_tables`), the active flag last; the tables'
# rows are padded to a power of two for Triton's block shapes.
_FIELDS = {"sphere": 5, "capsule": 8, "box": 16, "cylinder": 15, "ellipsoid": 17}


def _pow2(n: int) -> int:
    return 1 << max(0, int(n) - 1).bit_length()


# ---------------------------------------------------------------------------------------------
# Constant-folding scalars: a term is a Python float (an arm constant) or a traced [BLOCK] array.


def _mul(a: Any, b: Any) -> Any:
    if isinstance(a, float) and a == 0.0 or isinstance(b, float) and b == 0.0:
        return 0.0
    if isinstance(a, float) and a == 1.0:
        return b
    if isinstance(b, float) and b == 1.0:
        return a
    return a * b


def _sum(terms: list[Any]) -> Any:
    consts = sum(t for t in terms if isinstance(t, float))
    arrays = [t for t in terms if not isinstance(t, float)]
    if not arrays:
        return float(consts)
    out = functools.reduce(lambda x, y: x + y, arrays)
    return out + consts if consts != 0.0 else out


def _compose(T: list[list[Any]], A: np.ndarray | list[list[Any]]) -> list[list[Any]]:
    """``T @ A`` for affine 3×4 row blocks (the bottom row 0 0 0 1 implied)."""
    A = [[float(x) if isinstance(x, (np.floating, float, int)) else x for x in row] for row in A]
    return [[_sum([_mul(T[r][k], A[k][c]) for k in range(3)] + ([T[r][3]] if c == 3 else [])) for c in range(4)] for r in range(3)]


# ---------------------------------------------------------------------------------------------
# The arm's constants (host, from a concrete arm).


def _arm_constants(arm: Arm) -> dict[str, Any]:
    """The numbers the kernel is traced with: float64 numpy, rounded to float32 where they enter."""
    try:
        f = {k: np.asarray(getattr(arm, k), np.float64) for k in ("T_world_base", "T_link_tool", "sphere_center", "sphere_radius",
                                                                   "lower", "upper")}
        links, pairs = np.asarray(arm.sphere_link, np.int64), np.asarray(arm.self_pair, np.int64)
        with jax.ensure_compile_time_eval():  # a concrete arm closed over by a jitted caller: computed now
            P, PK, PK2 = (np.asarray(M, np.float64) for M in joint_rodrigues(arm, jnp.float32))  # eq. 2's terms, as fk has them
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError) as e:
        raise InputError("fused.is_free bakes the arm into its kernel, so the arm must be concrete (not traced) or carry "
                         "its collision_kernel (fused.with_kernel(arm) before jit); or use jaxplan.is_free") from e
    r32 = lambda x: np.asarray(x, np.float32).astype(np.float64)
    base = r32(f["T_world_base"])
    origin = base[:3, 3].copy()
    base[:3, 3] = 0.0  # the kernel works about the base's origin (the scene is shifted to match)
    return {"P": r32(P), "PK": r32(PK), "PK2": r32(PK2), "base": base, "origin": origin, "tool": r32(f["T_link_tool"]),
            "center": r32(f["sphere_center"]), "radius": r32(f["sphere_radius"]), "link": links, "pairs": pairs,
            "lower": r32(f["lower"]), "upper": r32(f["upper"])}


class ArmKernel:
    """An arm's numbers as the kernel's constants: a static (hashable) field of :class:`~jaxplan.Arm`.

    Equal, and hashed, by content (a digest of the constants), so jit reuses a program for equal
    arms and compiles anew for another.
    """

    def __init__(self, arm: Arm):
        self.constants = _arm_constants(arm)
        h = hashlib.sha256()
        for k in sorted(self.constants):
            h.update(k.encode() + np.ascontiguousarray(self.constants[k]).tobytes())
        self.digest = h.hexdigest()[:16]

    def __hash__(self) -> int:
        return hash(self.digest)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ArmKernel) and other.digest == self.digest

    def __repr__(self) -> str:
        return f"ArmKernel({self.digest})"


def with_kernel(arm: Arm) -> Arm:
    """``arm`` whose :func:`jaxplan.geometry.is_free` runs this module's kernel (host; a concrete arm).

    The kernel then serves every collision test the arm goes through, also inside jitted programs
    where the arm is traced: the planner's stages (``PlannerConfig(collision="fused")``). Replacing
    any of the arm's arrays drops it (``Arm.replace``).

    Raises:
      InputError: a traced arm.
    """
    return arm.replace(collision_kernel=ArmKernel(arm))


# ---------------------------------------------------------------------------------------------
# The scene as kernel tables (traceable).


def _active(mask: Array) -> Array:
    return mask.astype(jnp.float32)


def obstacle_tables(scene: Scene, origin: np.ndarray | None = None) -> dict[str, Array]:
    """Each primitive kind with slots as a [rows, pow2(capacity)] float32 table, fields down the rows.

    sphere: centre xyz, radius; capsule: a xyz, b − a xyz, radius; box: centre xyz, rotation
    (row-major, box → world), half extents; cylinder: centre, rotation, radius, half length;
    ellipsoid: centre, rotation, 1 / radii, 1 / min radius. The last field is the slot's active flag. A
    kind without slots has no table. ``"ground"`` is [2, 1]: ``z``, present. Positions are relative
    to ``origin`` [3] (default 0).
    """
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    o = jnp.zeros(3, jnp.float32) if origin is None else f32(origin)
    at = lambda x: f32(x) - o[None]
    cols = {
        "sphere": lambda: [at(scene.sphere_center), f32(scene.sphere_radius)[:, None], _active(scene.sphere_mask)[:, None]],
        "capsule": lambda: [at(scene.capsule_a), f32(scene.capsule_b) - f32(scene.capsule_a), f32(scene.capsule_radius)[:, None],
                            _active(scene.capsule_mask)[:, None]],
        "box": lambda: [at(scene.box_center), f32(scene.box_rot).reshape(-1, 9), f32(scene.box_half), _active(scene.box_mask)[:, None]],
        "cylinder": lambda: [at(scene.cylinder_center), f32(scene.cylinder_rot).reshape(-1, 9), f32(scene.cylinder_radius)[:, None],
                             f32(scene.cylinder_half_length)[:, None], _active(scene.cylinder_mask)[:, None]],
        "ellipsoid": lambda: [at(scene.ellipsoid_center), f32(scene.ellipsoid_rot).reshape(-1, 9),
                              1.0 / jnp.maximum(f32(scene.ellipsoid_radii), 1e-12),
                              1.0 / jnp.maximum(jnp.min(f32(scene.ellipsoid_radii), -1, keepdims=True), 1e-12),
                              _active(scene.ellipsoid_mask)[:, None]],
    }
    out = {}
    for kind, make in cols.items():
        n = scene.capacity(kind)
        if n == 0:
            continue
        t = jnp.concatenate(make(), axis=-1).T  # [fields, n]
        assert t.shape[0] == _FIELDS[kind], (kind, t.shape)
        rows = _pow2(t.shape[0])
        out[kind] = jnp.zeros((rows, _pow2(n)), jnp.float32).at[: t.shape[0], :n].set(t)
    out["ground"] = jnp.stack([f32(scene.ground_z) - o[2], _active(scene.has_ground)])[:, None]
    return out


# ---------------------------------------------------------------------------------------------
# The kernel.


def _centres(c: dict[str, Any], q: list[Array]) -> list[tuple[Any, Any, Any]]:
    """Eq. 1–2 unrolled on [BLOCK] joint angles: every sphere's world centre (3 [BLOCK] arrays)."""
    T = [[float(x) for x in row] for row in c["base"][:3]]
    frames = [T]
    for i, qi in enumerate(q):
        s, v = jnp.sin(qi), 1.0 - jnp.cos(qi)
        A = [[_sum([float(c["P"][i][r][k]), _mul(s, float(c["PK"][i][r][k])), _mul(v, float(c["PK2"][i][r][k]))]) for k in range(4)]
             for r in range(3)]
        T = _compose(T, A)
        frames.append(T)
    frames.append(_compose(T, c["tool"][:3]))
    out = []
    for o, l in zip(c["center"], c["link"]):
        F = frames[int(l)]
        out.append(tuple(_sum([_mul(F[r][k], float(o[k])) for k in range(3)] + [F[r][3]]) for r in range(3)))
    return out


def _tree_max(xs: list[Array]) -> Array:
    """The maximum of [BLOCK] arrays as a balanced tree (depth log2 of their number, not a chain)."""
    while len(xs) > 1:
        xs = [jnp.maximum(xs[k], xs[k + 1]) if k + 1 < len(xs) else xs[k] for k in range(0, len(xs), 2)]
    return xs[0]


def _pairs_by_first(pairs: np.ndarray) -> list[tuple[int, list[int]]]:
    """Self pairs grouped by their first sphere, in order: ``[(i, [j, ...]), ...]``."""
    out: dict[int, list[int]] = {}
    for i, j in np.asarray(pairs, np.int64).tolist():
        out.setdefault(i, []).append(j)
    return sorted(out.items())


def _kernel(c: dict[str, Any], kinds: tuple[str, ...], slots: tuple[int, ...], q_ref, margin_ref, *refs):
    """One block of configurations: one int32 flag of contact, or-ed with each test's answer.

    ``slots``: each kind's capacity, the loop's static trip count (the tables' columns are padded to
    a power of two). The self pairs come first, while only the centres are live: after the obstacle
    loop their straight-line code spilled ~1.7 KB a thread to local memory in the ``triton``
    package's build of the kernel for sm_90a (255 registers; ``experiments/20_kernel_sass.py``),
    and none before it. Each sphere's pairs, and each sphere obstacle's spheres, reduce as a balanced
    tree of maxima compared once (``max_j g_j >= t`` for ``g_j >= t``), not as a compare, a select
    and an integer or per test: that build runs ~8,400 instructions a configuration against ~11,700
    at 20 obstacles. The GPU's own build (XLA's Triton) runs as fast as the form before, not faster
    (2²⁰ configurations, 20 obstacles: H100 kernel 427 against 430 µs under ``ncu``, 255 registers
    and 12.5 % occupancy for both, issue slots 79–81 % busy; calls 0.87 against 0.88 ms on an
    H200, ``experiments/19_kernel_ab.py``), but it compiles faster: 5.3–5.4 against 6.5–7.0 s on
    the H100, 7.6 against 11.3 s on the H200. Before (session 32, same experiment): the int32 flag
    ran 1.4–1.6x faster than one boolean reduction of all the self pairs, and 1.3–1.8x faster than
    float ``g >= 0`` maxima of every test after the obstacle loop; a loop to a traced count of the
    slots in use, 1.1–1.3x slower than to the static capacity.
    """
    *tables, out_ref = refs
    tab = dict(zip(kinds, tables))
    n = len(c["lower"])
    q = [q_ref[:, i] for i in range(n)]
    m = margin_ref[0, 0]
    ok = functools.reduce(jnp.logical_and, [(qi >= float(c["lower"][i])) & (qi <= float(c["upper"][i])) for i, qi in enumerate(q)])
    cen = _centres(c, q)
    radius = [float(r) for r in c["radius"]]
    for k, (x, y, z) in enumerate(cen):  # a sphere of a link without joints above it is a constant
        x, y, z = (jnp.full_like(q[0], v) if isinstance(v, float) else v for v in (x, y, z))
        cen[k] = (x, y, z, 0.5 * (x * x + y * y + z * z - radius[k] * radius[k]))  # and a_p = (|p|² − r²) / 2
    hit = jnp.zeros(q[0].shape, jnp.int32)
    for i, js in _pairs_by_first(c["pairs"]):  # |c_i − c_j|² <= (r_i + r_j)²  <=>  max_j c_i·c_j − (a_j − r_i r_j) >= a_i
        a = cen[i]
        g = _tree_max([a[0] * b[0] + (a[1] * b[1] + (a[2] * b[2] - (b[3] - radius[i] * radius[j]))) for j in js for b in [cen[j]]])
        hit = hit | (g >= a[3]).astype(jnp.int32)

    def over_slots(kind: str, n_slots: int, hit):
        ref = tab[kind]
        rows = _FIELDS[kind]
        prep = preps.get(kind, lambda v: v)

        def body(j, hit):
            v = [ref[i, j] for i in range(rows)]
            act = v[-1] > 0.5
            v = prep(v)
            if kind in scores:  # contact <=> some arm sphere scores >= the threshold: their maximum compared once
                score, threshold = scores[kind]
                h = _tree_max([score(v, p, r) for p, r in zip(cen, radius)]) >= threshold(v)
            else:
                h = functools.reduce(jnp.logical_or, [tests[kind](v, p, r) for p, r in zip(cen, radius)])
            return hit | (h & act).astype(jnp.int32)

        return jax.lax.fori_loop(0, n_slots, body, hit)  # the scene's capacity, not the table's padding

    def sq(d):
        return d[0] * d[0] + d[1] * d[1] + d[2] * d[2]

    def local(p, v):  # Rᵀ (p − centre), rotation row-major in v[3:12]
        d = (p[0] - v[0], p[1] - v[1], p[2] - v[2])
        return tuple(d[0] * v[3 + k] + d[1] * v[6 + k] + d[2] * v[9 + k] for k in range(3))

    def sphere_prep(v):  # per slot: the centre, R + m and b = (|c|² − (R + m)²) / 2
        Rm = v[3] + m
        return v[:3] + [Rm, 0.5 * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2] - Rm * Rm)]

    def sphere_score(v, p, r):  # |p − c|² <= (R + m + r)²  <=>  p·c + (R + m)·r − a_p >= b
        return p[0] * v[0] + (p[1] * v[1] + (p[2] * v[2] + (v[3] * r - p[3])))

    def capsule(v, p, r):
        pa = (p[0] - v[0], p[1] - v[1], p[2] - v[2])
        ab2 = jnp.maximum(v[3] * v[3] + v[4] * v[4] + v[5] * v[5], 1e-12)
        s = jnp.clip((pa[0] * v[3] + pa[1] * v[4] + pa[2] * v[5]) / ab2, 0.0, 1.0)
        t = v[6] + m + r
        return sq((pa[0] - s * v[3], pa[1] - s * v[4], pa[2] - s * v[5])) <= t * t

    def box(v, p, r):
        lp = local(p, v)
        e = [jnp.maximum(jnp.abs(lp[k]) - v[12 + k], 0.0) for k in range(3)]
        t = m + r
        return sq(e) <= t * t

    def cylinder(v, p, r):
        lp = local(p, v)
        er = jnp.maximum(jnp.sqrt(lp[0] * lp[0] + lp[1] * lp[1]) - v[12], 0.0)
        ez = jnp.maximum(jnp.abs(lp[2]) - v[13], 0.0)
        t = m + r
        return er * er + ez * ez <= t * t

    def ellipsoid(v, p, r):
        lp = local(p, v)
        s2 = sq(tuple(lp[k] * v[12 + k] for k in range(3)))  # inverse semi-axes: 1.16x on the orchard (H200, 2²⁰)
        t = 1.0 + (m + r) * v[15]
        return s2 <= t * t

    preps = {"sphere": sphere_prep}
    scores = {"sphere": (sphere_score, lambda v: v[4])}
    tests = {"capsule": capsule, "box": box, "cylinder": cylinder, "ellipsoid": ellipsoid}
    for kind, n_slots in zip(kinds[:-1], slots):
        hit = over_slots(kind, n_slots, hit)
    g = tab["ground"]
    gz, present = g[0, 0], g[1, 0] > 0.5
    ground = functools.reduce(jnp.logical_or, [p[2] - r <= gz + m for p, r in zip(cen, radius)])
    hit = hit | (ground & present).astype(jnp.int32)
    out_ref[:] = (ok & (hit == 0)).astype(jnp.int32)


def _on_gpu() -> bool:
    return jax.default_backend() == "gpu"


def launch_shape(n_configs: int, block: int | None = None, num_warps: int | None = None) -> tuple[int, int]:
    """(configurations a kernel program, GPU warps a program) for a call of ``n_configs``: the given
    values, else :func:`is_free`'s defaults (``BLOCK``, or the power of two that holds a smaller call,
    at least 16; one warp per 32 configurations).

    Raises:
      InputError: ``block`` not a power of two.
    """
    block = min(BLOCK, max(16, _pow2(n_configs))) if block is None else block
    if not (isinstance(block, int) and block >= 1 and block & (block - 1) == 0):
        raise InputError(f"block must be a power of two >= 1, got {block!r}")
    return block, max(1, block // 32) if num_warps is None else num_warps


def kernel_inputs(arm: Arm, scene: Scene) -> tuple[dict[str, Any], tuple[str, ...], tuple[int, ...], list[Array]]:
    """What :func:`launch` takes besides the joint angles and margin: the arm's kernel constants, the
    kinds with tables (then ``"ground"``), each primitive kind's capacity and the tables themselves."""
    c = (arm.collision_kernel or ArmKernel(arm)).constants
    tables = obstacle_tables(scene, c["origin"])
    kinds = tuple(tables)
    return c, kinds, tuple(scene.capacity(k) for k in kinds[:-1]), list(tables.values())


def launch(c: dict[str, Any], kinds: tuple[str, ...], slots: tuple[int, ...], qs: Array, margin: Array, tables: list[Array],
           block: int, num_warps: int, interpret: bool | None = None) -> Array:
    """[Np] int32, 1 where free: the kernel alone, over joint angles ``qs`` [Np, n] (Np a multiple of
    ``block``) already laid out, ``margin`` [1, 1] and :func:`obstacle_tables`' values in ``kinds``'
    order (``slots``: each primitive kind's capacity; :func:`kernel_inputs`). :func:`is_free` prepares these;
    ``experiments/22_call_anatomy.py`` times the kernel apart from the rest of the call through it."""
    from jax.experimental import pallas as pl

    interpret = not _on_gpu() if interpret is None else interpret
    kwargs = {}
    if not interpret:
        from jax.experimental.pallas import triton as plt

        kwargs["compiler_params"] = plt.CompilerParams(num_warps=num_warps, num_stages=1)
    whole = lambda shape: pl.BlockSpec(shape, lambda i: (0,) * len(shape))
    Np, n = qs.shape
    return pl.pallas_call(
        functools.partial(_kernel, c, kinds, slots),
        out_shape=jax.ShapeDtypeStruct((Np,), jnp.int32),
        grid=(Np // block,),
        in_specs=[pl.BlockSpec((block, n), lambda i: (i, 0)), whole((1, 1))] + [whole(t.shape) for t in tables],
        out_specs=pl.BlockSpec((block,), lambda i: (i,)),
        interpret=interpret,
        name="jaxplan_fused_is_free",
        **kwargs,
    )(qs, margin, *tables)


def triton_ir(fn, *args) -> list[str]:
    """The Triton IR (MLIR text) of every Pallas kernel in the program ``fn(*args)``, lowered for CUDA on
    any machine (``jax.export``; no GPU needed). For inspection (``experiments/20_kernel_sass.py``, the
    tests); it hooks a private JAX module, ``jax._src.pallas.triton.pallas_call_registration``."""
    from jax._src.pallas.triton import pallas_call_registration as reg

    from .compiling import jit

    seen, lower = [], reg.lowering.lower_jaxpr_to_triton_module

    def capture(*a, **k):
        out = lower(*a, **k)
        seen.append(out.module.operation.get_asm(enable_debug_info=False))
        return out

    reg.lowering.lower_jaxpr_to_triton_module = capture
    try:
        jax.export.export(jit(fn), platforms=["cuda"],
                          disabled_checks=[jax.export.DisabledSafetyCheck.custom_call("__gpu$xla.gpu.triton")])(*args)
    finally:
        reg.lowering.lower_jaxpr_to_triton_module = lower
    return seen


def is_free(arm: Arm, scene: Scene, q: Array, margin: Array | float = 0.0, *, block: int | None = None, num_warps: int | None = None,
            interpret: bool | None = None) -> Array:
    """[...] bool: :func:`jaxplan.geometry.is_free` (limits, obstacle clearance ``> margin``, no self-contact) in one kernel.

    Args:
      arm: a concrete arm (its numbers become kernel constants), or one with a ``collision_kernel``
        (:func:`with_kernel`), which may be traced.
      scene: one unbatched scene.
      q: [..., n] joint angles, rad; any number of configurations (padded to whole blocks).
      margin: obstacle margin, m (>= 0).
      block: configurations per kernel program (a power of two; default :data:`BLOCK`, or the power of
        two that holds the call's configurations where that is fewer, at least 16).
      num_warps: GPU warps per program (Triton; default one per 32 configurations of a block).
      interpret: run Pallas' interpreter instead of the GPU kernel; default: only where no GPU is.

    Raises:
      InputError: q not [..., n]; a batched scene; a Python margin below 0 or NaN; ``block`` not a
        power of two; a traced arm without a ``collision_kernel``.
    """
    q = jnp.asarray(q)
    n = arm.n_joints
    check_joint_angles(q, n)
    if np.ndim(scene.ground_z) != 0:
        raise InputError(f"fused.is_free checks against one scene; got a batch of {np.shape(scene.ground_z)[0]} "
                         "(use jaxplan.is_free with vmap for a scene per configuration)")
    check_clearance_margin(margin)
    lead = q.shape[:-1]
    N = int(np.prod(lead, dtype=np.int64))
    block, num_warps = launch_shape(N, block, num_warps)
    if N == 0:
        return jnp.zeros(lead, bool)
    Np = max(block, -(-N // block) * block)
    sg = jax.lax.stop_gradient  # a yes/no answer: no tangent enters the kernel
    qs = sg(q.reshape(N, n).astype(jnp.float32))  # read in place, [block, n] a program (a transposed copy
    if Np != N:  # took 0.25 of the call's 2.3 ms at 2²² configurations on the H100)
        qs = jnp.pad(qs, ((0, Np - N), (0, 0)))
    c, kinds, slots, tables = kernel_inputs(arm, scene)
    margin = sg(jnp.full((1, 1), margin, jnp.float32))
    run = _empty_safe(lambda qs, m, *t: launch(c, kinds, slots, qs, m, list(t), block, num_warps, interpret))
    return run(qs, margin, *(sg(t) for t in tables))[:N].reshape(lead) > 0


def _empty_safe(f):
    """``f`` whose ``vmap`` over an empty axis, at any depth, returns zeros and launches nothing
    (``pallas_call``'s batching rule would fail on a grid axis of size 0); any other ``vmap`` is
    Pallas' own, guarded again, so an empty axis outside a non-empty one is caught too."""
    check = jax.custom_batching.custom_vmap(f)

    @check.def_vmap
    def rule(B, in_batched, *args):
        if B == 0:
            one = [jax.ShapeDtypeStruct(a.shape[1:] if b else a.shape, a.dtype) for a, b in zip(args, in_batched)]
            out = jax.eval_shape(f, *one)
            return jnp.zeros((0,) + out.shape, out.dtype), True
        axes = tuple(0 if b else None for b in in_batched)
        return _empty_safe(lambda *a: jax.vmap(f, in_axes=axes)(*a))(*args), True

    return check
