"""jaxplan's programs compile with its XLA options (autotuning off unless XLA_FLAGS names a level)."""

import pathlib
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplan as jp
from jaxplan import compiling


def test_autotuning_is_off_unless_xla_flags_names_a_level(monkeypatch):
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    assert compiling.compiler_options() == {"xla_gpu_autotune_level": 0}
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    assert compiling.compiler_options() == {"xla_gpu_autotune_level": 0}
    monkeypatch.setenv("XLA_FLAGS", "--xla_gpu_autotune_level=4")
    assert compiling.compiler_options() == {}


def test_jit_hands_the_options_to_xla(monkeypatch):
    """An option XLA does not know is refused at compile time: proof the options reach the compiler."""
    f = compiling.jit(lambda x: 2 * x)
    assert float(f(jnp.float32(3.0))) == 6.0
    monkeypatch.setattr(compiling, "compiler_options", lambda: {"xla_no_such_option": 1})
    g = compiling.jit(lambda x: 2 * x)
    with pytest.raises(Exception, match="xla_no_such_option"):
        g(jnp.float32(3.0))
    h = compiling.jit(static_argnames=("k",))(lambda x, k: k * x)  # the decorator form
    with pytest.raises(Exception, match="xla_no_such_option"):
        h(jnp.float32(3.0), k=2)


def test_no_module_compiles_around_the_options():
    """Every program of the package goes through compiling.jit: no bare jax.jit outside it (doctests aside)."""
    root = pathlib.Path(jp.__file__).parent
    bare = [f"{p.name}:{i}" for p in sorted(root.glob("*.py")) if p.name != "compiling.py"
            for i, line in enumerate(p.read_text().splitlines(), 1)
            if re.search(r"\bjax\.jit\b", line) and not line.strip().startswith(">>>")]
    assert not bare, bare


# ---------------------------------------------------------------------------------------------
# The program cache: a new process loads the traced program instead of tracing it.

TRACES = [0]


def _scaled_norms(x, w, *, power):
    """A module-level program of the kind the cache serves: arrays in, a static number."""
    TRACES[0] += 1  # runs at trace time only
    return {"n": jnp.sum(jnp.abs(x * w.reshape((1,) * (x.ndim - 1) + w.shape)) ** power, axis=-1), "first": x[..., 0]}


def _times(x, *, k):
    return x * k


def _power(x, n=3):
    return x**n


def _checked(x):
    if x.shape != (3,):
        raise jp.InputError(f"x must be [3], got {x.shape}")
    return x


def _key_uniform(key, x):
    return x + jax.random.uniform(key, x.shape)


def _uniform(key):
    return jax.random.uniform(key, (4,))


def _tagged(x, *, tag):
    return x


class _Loose:  # hashable but no canonical form: its repr names its address
    pass


@pytest.fixture
def program_cache(tmp_path, monkeypatch):
    """The cache on in a fresh folder, serving this module's programs too (built after the switch)."""
    monkeypatch.setattr(compiling, "SERVED_PACKAGES", compiling.SERVED_PACKAGES + (__name__,))
    folder = tmp_path / "programs"
    compiling.enable_program_cache(folder)
    yield folder
    compiling.enable_program_cache(None)


@pytest.fixture
def exports(monkeypatch):
    """Counts jax.export.export calls: a program loaded from the folder is not exported (traced) again."""
    n, real = [0], jax.export.export

    def counted(*a, **k):
        n[0] += 1
        return real(*a, **k)

    monkeypatch.setattr(jax.export, "export", counted)
    return n


def _new_process(folder):
    """What a new process with the same folder starts from: no program in memory."""
    compiling.enable_program_cache(folder)


def _entries(folder):
    return sorted(p.name for p in folder.glob("*.pkl"))


def test_program_cache_serves_a_new_process_without_tracing(program_cache):
    scaled_norms = compiling.jit(static_argnames=("power",))(_scaled_norms)
    x = np.linspace(-1.0, 2.0, 12, dtype=np.float32).reshape(4, 3)
    w = jnp.asarray([1.0, 2.0, 3.0])
    plain = jax.jit(_scaled_norms, static_argnames=("power",))(x, w, power=3)
    before = TRACES[0]
    first = scaled_norms(x, w, power=3)
    assert TRACES[0] == before + 1 and len(_entries(program_cache)) == 1
    _new_process(program_cache)
    again = scaled_norms(x, w=w, power=3)  # keyword or positional: the same program
    assert TRACES[0] == before + 1  # loaded, not traced
    for out in (first, again):
        np.testing.assert_allclose(out["n"], plain["n"], rtol=1e-6)
        np.testing.assert_array_equal(out["first"], plain["first"])
    scaled_norms(x, w, power=2)  # another static argument
    scaled_norms(x[:2], w, power=3)  # another shape
    scaled_norms(x.astype(np.float16), w, power=3)  # another dtype
    assert TRACES[0] == before + 4 and len(_entries(program_cache)) == 4


def test_program_cache_keys_on_static_types_and_jax_settings(program_cache):
    """2 and 2.0 are two programs (as under jax.jit); so are two PRNG implementations or rank-promotion modes."""
    times = compiling.jit(static_argnames=("k",))(_times)
    x = jnp.arange(3)
    assert times(x, k=2).dtype == jnp.int32 and times(x, k=2.0).dtype == jnp.float32
    uniform = compiling.jit(_uniform)
    key = jax.random.PRNGKey(0)
    for flag in (True, False):
        with jax.threefry_partitionable(flag):
            np.testing.assert_array_equal(uniform(key), jax.jit(_uniform)(key))
    _new_process(program_cache)
    for flag in (False, True):  # from the folder now: each setting its own entry
        with jax.threefry_partitionable(flag):
            np.testing.assert_array_equal(uniform(key), jax.jit(_uniform)(key))
    with jax.numpy_rank_promotion("raise"), pytest.raises(ValueError, match="rank"):
        compiling.jit(static_argnames=("power",))(_scaled_norms)(jnp.ones((2, 3)), jnp.ones((1, 3)), power=1)


def test_program_cache_keeps_unpassed_defaults_constant(program_cache):
    """A dynamic parameter left at its default is a constant of the trace, as under jax.jit (x**3, not pow(x, 3.0))."""
    power = compiling.jit(_power)
    x = jnp.linspace(0.5, 3.0, 1000)
    np.testing.assert_array_equal(power(x), jax.jit(_power)(x))
    np.testing.assert_array_equal(power(x, 2.0), jax.jit(_power)(x, 2.0))


def test_program_cache_leaves_transformations_to_jax(program_cache):
    """Under grad and vmap the arguments are tracers: plain jax.jit, the same derivatives, nothing written."""
    scaled_norms = compiling.jit(static_argnames=("power",))(_scaled_norms)
    x = jnp.asarray([[0.3, -0.7, 1.1]])
    w = jnp.asarray([1.0, 2.0, 3.0])
    g = jax.grad(lambda w: scaled_norms(x, w, power=2)["n"].sum())(w)
    np.testing.assert_allclose(g, 2 * w * x[0] ** 2, rtol=1e-6)
    v = jax.vmap(lambda xi: scaled_norms(xi, w, power=2)["n"])(x)
    np.testing.assert_allclose(v, jnp.sum((x * w[None]) ** 2, -1), rtol=1e-6)
    with jax.disable_jit():
        before = TRACES[0]
        scaled_norms(x, w, power=2)
        assert TRACES[0] == before + 1  # the Python body ran
    assert _entries(program_cache) == []


def test_program_cache_leaves_typed_keys_to_jax(program_cache):
    """A typed PRNG key (jax.random.key) is an array kind without a plain dtype: traced as usual, same numbers."""
    f = compiling.jit(_key_uniform)
    key, x = jax.random.key(3), jnp.zeros(4)
    np.testing.assert_array_equal(f(key, x), jax.jit(_key_uniform)(key, x))
    assert _entries(program_cache) == []


def test_program_cache_traces_what_it_cannot_key(program_cache, monkeypatch):
    """Lambdas, closures, other packages' functions and static arguments without a canonical form are traced
    in every process."""
    scale = 3.0
    f = compiling.jit(lambda x: scale * x)
    h = compiling.jit(static_argnames=("tag",))(_tagged)
    assert float(f(jnp.float32(2.0))) == 6.0
    assert float(h(jnp.float32(2.0), tag=_Loose())) == 2.0
    monkeypatch.setattr(compiling, "SERVED_PACKAGES", ("jaxplan.",))
    assert float(compiling.jit(static_argnames=("k",))(_times)(jnp.float32(2.0), k=2)) == 4.0  # this module: not served now
    assert _entries(program_cache) == []


def test_program_cache_rewrites_an_unreadable_entry(program_cache):
    scaled_norms = compiling.jit(static_argnames=("power",))(_scaled_norms)
    x, w = np.ones((2, 3), np.float32), np.ones(3, np.float32)
    scaled_norms(x, w, power=1)
    (entry,) = program_cache.glob("*.pkl")
    entry.write_bytes(b"not a program")
    _new_process(program_cache)
    before = TRACES[0]
    np.testing.assert_allclose(scaled_norms(x, w, power=1)["n"], [3.0, 3.0])
    assert TRACES[0] == before + 1 and entry.read_bytes() != b"not a program"


def test_program_cache_keys_on_the_source(program_cache, monkeypatch):
    """An edited jaxplan (another fingerprint) or an edited defining file never loads the old entries."""
    scaled_norms = compiling.jit(static_argnames=("power",))(_scaled_norms)
    x, w = np.ones((2, 3), np.float32), np.ones(3, np.float32)
    scaled_norms(x, w, power=1)
    real = compiling._fingerprint()
    compiling._FINGERPRINT[0] = None
    assert compiling._fingerprint() == real  # computed from the files: the same files, the same fingerprint
    monkeypatch.setattr(compiling, "_FINGERPRINT", ["edited jaxplan"])
    _new_process(program_cache)
    before = TRACES[0]
    scaled_norms(x, w, power=1)
    monkeypatch.setattr(compiling, "_source_hash", lambda fun: "edited test module")
    _new_process(program_cache)
    scaled_norms(x, w, power=1)
    assert TRACES[0] == before + 2 and len(_entries(program_cache)) == 3


def test_program_cache_falls_back_when_export_refuses(program_cache, monkeypatch):
    scaled_norms = compiling.jit(static_argnames=("power",))(_scaled_norms)

    def refuse(*a, **k):
        raise NotImplementedError("this program does not export")

    monkeypatch.setattr(jax.export, "export", refuse)
    x, w = np.ones((2, 3), np.float32), np.ones(3, np.float32)
    np.testing.assert_allclose(scaled_norms(x, w, power=1)["n"], [3.0, 3.0])
    assert _entries(program_cache) == []
    monkeypatch.undo()  # the real export again: an error at trace time still reaches the caller
    compiling.enable_program_cache(program_cache)
    monkeypatch.setattr(compiling, "SERVED_PACKAGES", compiling.SERVED_PACKAGES + (__name__,))
    with pytest.raises(jp.InputError, match="x must be"):
        compiling.jit(_checked)(jnp.zeros(2))


def test_plan_batch_through_the_program_cache(program_cache, exports):
    """A planner call in a 'new process' loads every stage (exports nothing) and plans exactly as a traced one."""
    arm = jp.arms.ur5()
    scene, pr, _ = jp.scenes.tabletop_set(1, 4, n_per_scene=3, seed=0, arm=arm)
    cfg = jp.batch.for_method("apf")
    call = lambda: jp.plan_batch(arm, scene, pr.q_start, pr.q_goal, key=jax.random.PRNGKey(0), config=cfg, on_invalid="status")
    compiling.enable_program_cache(None)
    plain = call()
    compiling.enable_program_cache(program_cache)
    call()
    assert exports[0] >= 3 and len(_entries(program_cache)) == exports[0]  # the call's stages (APF, finish, clearance, ...)
    _new_process(program_cache)
    exports[0] = 0
    loaded = call()
    assert exports[0] == 0  # every stage loaded, none traced
    np.testing.assert_array_equal(loaded.status, plain.status)
    np.testing.assert_array_equal(loaded.n_waypoints, plain.n_waypoints)
    np.testing.assert_allclose(loaded.path, plain.path, atol=1e-6)


def test_programs_nest_in_jit_and_grad():
    """A jaxplan program called inside a user's jit or grad runs there (XLA options belong to the outer program)."""
    scaled_norms = compiling.jit(static_argnames=("power",))(_scaled_norms)
    x = jnp.asarray([[0.3, -0.7, 1.1]])
    w = jnp.asarray([1.0, 2.0, 3.0])
    g = jax.grad(lambda w: scaled_norms(x, w, power=2)["n"].sum())(w)
    np.testing.assert_allclose(g, 2 * w * x[0] ** 2, rtol=1e-6)
    j = jax.jit(lambda w: scaled_norms(np.ones((1, 3), np.float32), w, power=1)["n"])(w)  # concrete x, traced w
    np.testing.assert_allclose(j, [6.0])
    k = jax.jit(lambda: scaled_norms(np.ones((1, 3), np.float32), np.ones(3, np.float32), power=1)["n"])()  # no tracer at all
    np.testing.assert_allclose(k, [3.0])
