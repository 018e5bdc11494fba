"""How jaxplan compiles its programs: :func:`jit` is :func:`jax.jit` with its XLA options, plus a
program cache that spares a new process the tracing.

**XLA options.** Autotuning is off (``xla_gpu_autotune_level = 0``). XLA:GPU autotunes a program's
large fusions by compiling and timing candidate kernels on the device; for the planner's collision
checks that is most of a first call. Measured on an H200 (jax 0.11.2), the dense path re-check of
256 table-top problems (``batch._path_free_batch``, 1,024 samples each): **87.0 s to compile with
autotuning, 1.2 s without**, and 2.59 against 2.72 ms per warm call. The option is a GPU one: CPU
programs compile exactly as before. A user who wants autotuning back names the level in
``XLA_FLAGS`` before importing jaxplan (``XLA_FLAGS=--xla_gpu_autotune_level=4``): an explicit
level there is left to XLA.

**Program cache** (:func:`enable_program_cache`, turned on with JAX's persistent compilation cache
by ``jaxplan.cli.enable_compile_cache``). JAX's cache stores compiled executables, but a new process
still traces and lowers every program to find its cache key: for one ``plan_batch`` call of 16
table-top problems that was 4.4 s of tracing and 2.3 s of lowering (2-core CPU), most of a warm
start. With the program cache on, the first call of a program with new argument shapes and static
arguments exports it (:func:`jax.export.export`: the traced, lowered StableHLO) into the folder; a
later process loads that instead of tracing, and runs it through :meth:`jax.export.Exported.call`,
whose compilation JAX's own cache then serves. Measured (``experiments/05_cold_warm.py``, B = 16,
same machine and day): a warm-cache first call 7.5 s beyond a warm call before, 2.2 s with it; on an
H100 at B = 256, 3.4 s. A call through it costs ~20 µs more on the host (38 array leaves).

A program is served from the folder only where that cannot change its result:

- only jaxplan's own module-level functions are served (:data:`SERVED_PACKAGES`);
- the key holds the package's source (every ``jaxplan/*.py``), the jax and jaxlib versions, the
  platform and device kind, the JAX settings :func:`jax.jit` keys on (``jax_enable_x64``, the PRNG
  implementation, matmul precision, rank promotion, …), the static arguments (type and canonical
  form: ``None``, numbers, strings, enums, tuples and frozen dataclasses of those; anything else,
  and the program is traced as usual), and the shapes, dtypes and tree structure of the array
  arguments;
- a call under a transformation (``jax.grad``, ``vmap``, an outer ``jit``), under
  ``jax.disable_jit`` or ``jax.default_device``, with arrays on several devices or on another
  platform, or with typed PRNG keys among the arguments goes to plain :func:`jax.jit`;
- an entry that cannot be read is traced again and rewritten; writes are atomic.

Entries are Python pickles: the folder must be as trusted as the code (it is the user's own cache).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import inspect
import os
import pathlib
import pickle
import tempfile
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

AUTOTUNE_OPTION = "xla_gpu_autotune_level"

_FOLDER: list[str | None] = [None]  # the program cache's folder; None = off
_PROGRAMS: dict[tuple, Callable] = {}  # in-memory: call signature -> jitted Exported.call
_FINGERPRINT: list[str | None] = [None]  # hash of the package's source, computed once
_PLATFORM: list[str | None] = [None]  # the platform programs are exported for (jax.devices()[0])
SERVED_PACKAGES: tuple[str, ...] = ("jaxplan.",)  # modules whose programs the cache serves (their source is in the key)
_TRACER = getattr(jax.core, "Tracer", None) or jax._src.core.Tracer  # (jax.core's name may go)
_ARRAY = getattr(jax._src.array, "ArrayImpl", None)  # the concrete array type (without starting a backend)
# JAX internals the cache relies on (jax 0.10-0.11); where a later jax drops one, programs still run:
# every call then takes the option-free jit (no trace test) or plain jit (no trace context).
_top_level = getattr(jax._src.core, "trace_state_clean", lambda: False)  # True when nothing is tracing
# The JAX settings a trace depends on (x64, PRNG implementation, matmul precision, rank promotion, …):
# the context jax.jit keys its own cache on.
_jit_context = getattr(jax._src.config, "trace_context", None)


def compiler_options() -> dict[str, Any]:
    """The XLA options jaxplan compiles with: autotuning off, unless ``XLA_FLAGS`` names a level."""
    return {} if AUTOTUNE_OPTION in os.environ.get("XLA_FLAGS", "") else {AUTOTUNE_OPTION: 0}


def jit(fun: Callable | None = None, **kwargs: Any) -> Any:
    """:func:`jax.jit` with :func:`compiler_options` and the program cache; ``@jit`` or ``@jit(static_argnames=...)``.

    The result behaves as the :func:`jax.jit` object it wraps (``lower``, ``trace``, … are its own).
    """
    if fun is None:
        return functools.partial(jit, **kwargs)
    return Program(fun, **kwargs)


def enable_program_cache(folder: str | os.PathLike | None) -> str | None:
    """Turns the program cache on in ``folder`` (made if missing), or off with ``None``; returns the folder."""
    _PROGRAMS.clear()
    if folder is None:
        _FOLDER[0] = None
        return None
    os.makedirs(folder, exist_ok=True)
    _PLATFORM[0] = jax.devices()[0].platform
    _FOLDER[0] = os.fspath(folder)
    return _FOLDER[0]


class _Uncacheable(Exception):
    """A call the program cache must leave to plain jax.jit."""


_TRACE = object()  # in _PROGRAMS: this call signature goes to plain jax.jit


class Program:
    """A jaxplan program: :func:`jax.jit` of ``fun`` with jaxplan's options, served from the program cache when on."""

    def __init__(self, fun: Callable, **kwargs: Any):
        self._fun = fun
        self._jitted = jax.jit(fun, compiler_options=compiler_options(), **kwargs)
        self._nested = jax.jit(fun, **kwargs)  # inside an outer jit or grad: XLA options belong to the outer program
        functools.update_wrapper(self, fun)
        self._sig = inspect.signature(fun)
        self._static: tuple[str, ...] | None = _static_names(fun, self._sig, kwargs)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        if not _top_level():
            return self._nested(*args, **kwargs)  # (jax refuses compiler_options on a nested jit)
        if (_FOLDER[0] is None or self._static is None or _jit_context is None
                or jax.config.jax_disable_jit or jax.config.jax_default_device is not None):
            return self._jitted(*args, **kwargs)
        try:
            key, dyn = self._signature(args, kwargs)
        except _Uncacheable:
            return self._jitted(*args, **kwargs)
        run = _PROGRAMS.get(key)
        if run is None:
            run = _PROGRAMS[key] = self._load_or_export(key, dyn)
        return self._jitted(*args, **kwargs) if run is _TRACE else run(**dyn)

    def __getattr__(self, name: str) -> Any:  # lower, trace, eval_shape, ... of the jax.jit object
        return getattr(self._jitted, name)

    def _signature(self, args: tuple, kwargs: dict) -> tuple[tuple, dict]:
        """(in-memory key, dynamic arguments by name) of one call, or _Uncacheable."""
        try:
            bound = self._sig.bind(*args, **kwargs)
        except TypeError:
            raise _Uncacheable from None  # jax.jit reports the bad call
        given = bound.arguments  # unpassed dynamic defaults stay Python constants of the trace, as under jax.jit
        statics = tuple((n, type(v), v) for n in self._static
                        for v in [given[n] if n in given else self._sig.parameters[n].default])  # type: 2 is not 2.0
        dyn = {n: v for n, v in given.items() if n not in self._static}
        leaves, tree = jax.tree_util.tree_flatten(dyn)
        key = (self._fun, statics, tree, tuple(_aval_key(x) for x in leaves), _jit_context())
        try:
            hash(key)
        except TypeError:
            raise _Uncacheable from None  # an unhashable static argument: jax.jit reports it
        return key, dyn

    def _load_or_export(self, key: tuple, dyn: dict) -> Callable:
        """The jitted :meth:`Exported.call` for ``key``: read from the folder, else traced and written there."""
        _, statics, tree, avals, context = key
        name = f"{self._fun.__module__}.{self._fun.__qualname__}"
        try:
            described = repr((_fingerprint(), _source_hash(self._fun), name, [(n, _canonical(v)) for n, _, v in statics],
                              pickle.dumps(tree), avals, _context_text(context)))
        except (_Uncacheable, pickle.PicklingError, TypeError, AttributeError):
            return _TRACE  # a static argument or tree without a canonical form: traced as usual
        digest = hashlib.sha256(described.encode()).hexdigest()[:40]
        path = pathlib.Path(_FOLDER[0], f"{self._fun.__qualname__}-{digest}.pkl")
        exported = _read(path)
        if exported is None:
            traced = jax.jit(functools.partial(self._fun, **{n: v for n, _, v in statics}), compiler_options=compiler_options())
            try:
                exported = jax.export.export(traced)(**dyn)
            except Exception:  # noqa: BLE001 (a bad argument, which jax.jit raises again, or a program export refuses)
                return _TRACE
            _write(path, exported)
        return jax.jit(exported.call, compiler_options=compiler_options())


def _static_names(fun: Callable, sig: inspect.Signature, kwargs: dict) -> tuple[str, ...] | None:
    """The static parameters' names, or None where the program cache must not serve ``fun``."""
    if (not inspect.isfunction(fun) or fun.__closure__ or "<" in fun.__qualname__
            or not fun.__module__.startswith(SERVED_PACKAGES) or set(kwargs) - {"static_argnames", "static_argnums"}):
        return None  # lambdas, closures, local functions, other packages: their code is not all in the key
    params = list(sig.parameters.values())
    if any(p.kind not in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) or p.name == "self" for p in params):
        return None  # (Exported.call takes the arguments by name; its own first one is self)
    names = kwargs.get("static_argnames", ())
    nums = kwargs.get("static_argnums", ())
    names = (names,) if isinstance(names, str) else tuple(names)
    nums = (nums,) if isinstance(nums, int) else tuple(nums)
    return tuple(dict.fromkeys(names + tuple(params[i].name for i in nums)))


def _aval_key(x: Any) -> tuple:
    """(shape, dtype, weak type) of one array argument; _Uncacheable for tracers and multi-device arrays."""
    if type(x) is _ARRAY:  # the common case first: ~1 us a leaf (isinstance on jax.Array is an ABC check)
        devices = x.sharding.device_set
        if len(devices) != 1 or next(iter(devices)).platform != _PLATFORM[0]:
            raise _Uncacheable  # split over devices, or on another platform than the programs are exported for
        return (x.shape, x.dtype, x.weak_type)
    if isinstance(x, (_TRACER, jax.Array)):  # tracers, typed PRNG keys and other array kinds: plain jax.jit
        raise _Uncacheable
    if isinstance(x, (np.ndarray, np.generic)):
        return (x.shape, x.dtype, False)
    if isinstance(x, (bool, int, float, complex)):
        return ((), type(x).__name__, True)
    raise _Uncacheable


def _canonical(v: Any) -> Any:
    """A static argument in a form whose repr is its value (same in every process); else _Uncacheable."""
    if v is None or isinstance(v, (bool, int, float, complex, str)):
        return v
    if isinstance(v, enum.Enum):
        return (type(v).__module__, type(v).__qualname__, _canonical(v.value))
    if isinstance(v, (tuple, list)):
        return (type(v).__name__, tuple(_canonical(x) for x in v))
    if dataclasses.is_dataclass(v) and not isinstance(v, type) and type(v).__dataclass_params__.frozen:
        return (type(v).__module__, type(v).__qualname__, tuple((f.name, _canonical(getattr(v, f.name))) for f in dataclasses.fields(v)))
    raise _Uncacheable


def _context_text(context: tuple) -> str:
    """JAX's trace context (``_jit_context()``) as text that is the same in every process: values, with objects that have
    no value-like repr (the axis environment, empty at top level) by their type."""
    return repr(tuple(type(x).__qualname__ if " at 0x" in repr(x) else x for x in context))


def _source_hash(fun: Callable) -> str:
    """Hash of the file that defines ``fun`` (the package's own files are in :func:`_fingerprint`)."""
    try:
        return _file_hash(inspect.getsourcefile(fun))
    except (TypeError, OSError):
        raise _Uncacheable from None


@functools.cache
def _file_hash(path: str) -> str:
    """sha256 of one source file, read once per process (as :func:`_fingerprint` reads the package)."""
    return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()


def source_hash() -> str:
    """sha256 (hex) of the package's source files, names and contents: the same on every copy of the
    same code (the program cache keys on it; the experiments record it beside their results)."""
    h = hashlib.sha256()
    for p in sorted(pathlib.Path(__file__).parent.glob("*.py")):
        h.update(p.name.encode() + p.read_bytes())
    return h.hexdigest()


def _fingerprint() -> str:
    """Hash of everything a traced program depends on beyond its arguments: source, versions, platform."""
    if _FINGERPRINT[0] is None:
        h = hashlib.sha256(source_hash().encode())
        import jaxlib

        dev = jax.devices()[0]
        h.update(repr((jax.__version__, jaxlib.__version__, dev.platform, dev.device_kind, sorted(compiler_options().items()))).encode())
        _FINGERPRINT[0] = h.hexdigest()
    return _FINGERPRINT[0]


def _read(path: pathlib.Path) -> Any:
    """The Exported stored at ``path``, or None (missing, unreadable, or from another jax)."""
    try:
        with open(path, "rb") as f:
            exported = pickle.load(f)
    except Exception:  # noqa: BLE001 (missing, truncated, or written by another version: trace again)
        return None
    return exported if isinstance(exported, jax.export.Exported) else None


def _write(path: pathlib.Path, exported: Any) -> None:
    """Stores ``exported`` at ``path`` atomically; a program that cannot be pickled is simply not stored."""
    try:
        data = pickle.dumps(dataclasses.replace(exported, _get_vjp=None))  # the VJP builder is a closure
    except Exception:  # noqa: BLE001 (a program that does not pickle is traced in every process, as without the cache)
        return
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except OSError:  # a read-only or full cache folder costs speed, not results
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


# ---------------------------------------------------------------------------------------------
# Compiling ahead: a program's other argument sizes compiled in background threads.

#: Background threads that compile programs ahead (:func:`compile_ahead`), per platform; 0: none.
#: XLA releases the GIL while it compiles, so on a host with spare cores the compiles of a stage's
#: several subset sizes could overlap each other and the device's work: on an H200, 4,096 table-top
#: problems compiled 174 programs one after another in 185 s of a 217 s first call, the tree growth
#: at 5 sizes (``experiments/23_compile_buckets.py``). Opt in (e.g. ``AHEAD_WORKERS["accelerator"] =
#: 8``) until a GPU measurement decides the default: none has been made yet. On the 2-core CPU two
#: compiles side by side took as long as one after the other, and the planner's stage calls there
#: keep one size anyway (:data:`jaxplan.batch.CALL_ROWS`).
AHEAD_WORKERS = {"cpu": 0, "accelerator": 0}

_AHEAD: dict[tuple, Any] = {}  # signature -> Future of a compile in the background
_POOL: list[Any] = [None]


def ahead_workers() -> int:
    """:data:`AHEAD_WORKERS` of the default backend's platform; 0 while the program cache is on (its
    calls run exported programs, which a compile ahead would not serve)."""
    return 0 if _FOLDER[0] is not None else AHEAD_WORKERS["cpu" if jax.default_backend() == "cpu" else "accelerator"]


def _abstract(x: Any) -> Any:
    return jax.ShapeDtypeStruct(np.shape(x), x.dtype) if hasattr(x, "dtype") else x


def _ahead_key(program: Any, args: tuple, kw: dict) -> tuple:
    leaves, tree = jax.tree_util.tree_flatten(args)
    return (program, tree, tuple((np.shape(x), str(getattr(x, "dtype", type(x)))) for x in leaves),
            tuple(sorted(kw.items())))


def compile_ahead(program: Any, args: tuple, kw: dict) -> None:
    """Compiles the jitted ``program`` for the arguments ``args`` (arrays or ``jax.ShapeDtypeStruct``
    leaves) and static keywords ``kw`` in a background thread, once per signature, where
    :func:`ahead_workers` allows; a later call with arrays of those shapes runs the compiled
    executable (its jit cache holds it) once :func:`wait_ahead` has returned."""
    workers = ahead_workers()
    if workers < 1:
        return
    key = _ahead_key(program, args, kw)
    if key in _AHEAD:
        return
    if _POOL[0] is None:
        import atexit
        import concurrent.futures

        _POOL[0] = concurrent.futures.ThreadPoolExecutor(workers, thread_name_prefix="jaxplan-compile")
        atexit.register(cancel_ahead)
    abstract = jax.tree.map(_abstract, args)
    _AHEAD[key] = _POOL[0].submit(lambda: program.lower(*abstract, **kw).compile())


def compile_rows_ahead(program: Any, args: tuple, kw: dict, rows: Any, sizes: Any) -> None:
    """:func:`compile_ahead` of ``program`` at each row count of ``sizes`` (in that order): the
    arguments ``rows`` marks True have the leading axis of every leaf set to that count, the others
    stay as given."""
    if ahead_workers() < 1:
        return
    for P in sizes:
        shrink = lambda x, P=P: jax.ShapeDtypeStruct((P,) + np.shape(x)[1:], x.dtype)
        compile_ahead(program, tuple(jax.tree.map(shrink, a) if r else a for a, r in zip(args, rows)), kw)


def wait_ahead(program: Any, args: tuple, kw: dict) -> None:
    """Waits for a background compile of ``program`` for these arguments, if one was started (its
    failure is left to the call itself, which compiles and reports as usual)."""
    if not _AHEAD:
        return
    fut = _AHEAD.pop(_ahead_key(program, args, kw), None)
    if fut is not None and not fut.cancelled():
        fut.exception()  # waits; an exception stays there: the call compiles again and raises what jax raises


def cancel_ahead() -> None:
    """Drops the background compiles not started yet (a running one finishes)."""
    for fut in _AHEAD.values():
        fut.cancel()
    _AHEAD.clear()
