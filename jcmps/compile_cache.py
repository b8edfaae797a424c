"""An on-disk cache of compiled step programs, shared by every run on this machine.

A run's first chunk spends most of its time in XLA's compiler; the program depends only on the scene's static
model (scheme, solver, grid, capacities, chunk length), the jax/jaxlib version and the machine, so a second run of
the same scene, or a sweep of a float parameter, can load it from disk instead (JAX's persistent compilation
cache). ``import jcmps`` turns it on, in this order of precedence:

* a cache folder already configured for JAX (``JAX_COMPILATION_CACHE_DIR`` or ``jax.config``) is left as it is;
* ``JCMPS_COMPILE_CACHE=off`` (or ``0``, ``false``, ``no``) leaves the cache off;
* ``JCMPS_COMPILE_CACHE=/some/folder`` puts it there;
* otherwise ``$XDG_CACHE_HOME/jcmps/xla`` (``~/.cache/jcmps/xla``).

In the last two cases the entries go into a subfolder named for the processor (``machine_tag``): XLA:CPU
compiles for the host's instruction set and JAX's cache key does not include it, so a home folder shared by
machines of two CPU models (a cluster, a restarted cloud machine) would load code built for the other one; XLA
warns "Machine type used for XLA:CPU compilation doesn't match the machine type for execution ... could lead to
execution errors such as SIGILL" and runs it anyway.

Two kinds of entry live there. JAX's own: the compiled XLA executables of programs that took at least
``MIN_COMPILE_S`` to compile. And jcmps's (``programs/``): a run's chunk of steps traced and lowered to StableHLO
and serialised with ``jax.export`` (``chunk_program``), so that a later process skips the tracing and lowering as
well (about 6 s of the quickstart's 20 s; docs/benchmarks.md, "Compile time across runs"). A program's file is
named by a hash of everything that shapes it: the static model (scheme, solver, grid, probes, bodies, time
stepping), the chunk length, the shapes and dtypes of the inputs, the versions of jax, jaxlib, equinox and lineax,
the platform and jcmps's own source files, so an edit of the solver or an upgrade never reuses a stale program.
What the key cannot see is a traced code path chosen by something else at trace time (an environment variable
read inside the step, a monkeypatched function): run such experiments with ``JCMPS_COMPILE_CACHE=off``. Delete
the folder to reclaim the space.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import os
import platform
import sys
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

MIN_COMPILE_S = 1.0  # programs that compile faster are not written to disk
OFF = ("off", "0", "false", "no")


def default_folder() -> Path:
    """``$XDG_CACHE_HOME/jcmps/xla``, or ``~/.cache/jcmps/xla``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "jcmps" / "xla"


@functools.cache
def machine_tag() -> str:
    """``cpu-`` and 12 hex digits of a hash of this processor's model name and feature flags (``/proc/cpuinfo``;
    elsewhere ``platform.processor()`` and ``platform.machine()``): the same on every machine of one CPU model."""
    described = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            lines = f.read().split("\n\n")[0].splitlines()  # the first processor
        described = "\n".join(ln for ln in lines if ln.split(":")[0].strip() in ("model name", "flags", "Features",
                                                                                 "CPU part", "vendor_id"))
    except OSError:
        pass
    described = described or f"{platform.processor()} {platform.machine()}"
    return "cpu-" + hashlib.sha256(described.encode()).hexdigest()[:12]


def enable(folder: str | os.PathLike | None = None) -> str | None:
    """Turn JAX's persistent compilation cache on (see the module docstring); returns the folder in use, or None
    when the cache is off. An explicit ``folder`` overrides the environment but not a folder JAX already has; the
    entries go into its ``machine_tag`` subfolder."""
    current = jax.config.jax_compilation_cache_dir
    if current:
        return current
    setting = os.environ.get("JCMPS_COMPILE_CACHE", "").strip()
    if folder is None and setting.lower() in OFF:
        return None
    path = Path(folder or setting or default_folder()).expanduser() / machine_tag()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only home: run without the cache rather than fail
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    return str(path)


PROGRAMS = "programs"  # subfolder of the cache folder with the exported chunks
_LOADED: OrderedDict[str, Callable] = OrderedDict()  # this process's exported chunks, jitted, by key
_KEEP = 16  # at most this many in _LOADED (their executables are JAX's to free, ``jax.clear_caches``)


def programs_folder() -> Path | None:
    """The folder of the exported chunks, or None while JAX has no compilation cache (the cache is off)."""
    current = jax.config.jax_compilation_cache_dir
    return Path(current) / PROGRAMS if current else None


@functools.cache
def _source_digest() -> str:
    """A hash of jcmps's Python sources and of the versions its programs depend on."""
    h = hashlib.sha256()
    for name in ("jax", "jaxlib", "equinox", "lineax"):
        try:
            h.update(f"{name}={importlib.metadata.version(name)};".encode())
        except importlib.metadata.PackageNotFoundError:
            h.update(f"{name}=?;".encode())
    root = Path(__file__).parent
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def program_key(model, n_steps: int, args) -> str | None:
    """The hash that names the exported chunk of ``model`` and ``n_steps`` for inputs shaped like ``args`` (see
    the module docstring); None when the model's text is not complete (a long array shown with '...')."""
    with np.printoptions(threshold=sys.maxsize):
        text = repr(model)
    if "..." in text:
        return None
    leaves, tree = jax.tree.flatten(args)
    shapes = ";".join(f"{_dtype(x)}{tuple(np.shape(x))}" for x in leaves)
    h = hashlib.sha256()
    for part in (_source_digest(), jax.default_backend(), str(jax.config.jax_enable_x64), text, str(n_steps),
                 str(tree), shapes):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:40]


def _dtype(x) -> str:
    return str(getattr(x, "dtype", type(x).__name__))


def _strong(x):
    return jax.numpy.asarray(x, dtype=x.dtype) if getattr(x, "weak_type", False) else x


@functools.cache
def _register_pytrees() -> bool:
    """Make the chunk's input and output types serialisable; False when ``jax.export`` cannot serialise here."""
    try:
        from jax import export
        import flatbuffers  # noqa: F401  (what ``Exported.serialize`` needs)
    except ImportError:
        return False
    from .model import StepRecord
    from .particles import Physics, State
    for cls in (State, Physics, StepRecord):
        export.register_namedtuple_serialization(cls, serialized_name=f"jcmps.{cls.__name__}")
    return True


def chunk_program(chunk: Callable, model, n_steps: int, args) -> Callable | None:
    """``chunk`` (``jcmps.integrate.run_chunk``) for ``model`` and ``n_steps`` as a function of ``args`` (the
    state, the physics and the traced extras), loaded from the programs folder or exported there first, jitted;
    None when the cache is off or the program cannot be exported (the caller then calls ``chunk`` itself).

    The exported program is the same StableHLO that ``chunk`` lowers to, so results are identical; a file that
    cannot be read (a partial write, another version's format) is exported again and replaced."""
    folder = programs_folder()
    if folder is None or not _register_pytrees():
        return None
    key = program_key(model, n_steps, args)
    if key is None:
        return None
    if key in _LOADED:
        _LOADED.move_to_end(key)
        return _LOADED[key]
    from jax import export
    path = folder / f"{key}.jaxexport"
    exported = None
    if path.exists():
        try:
            exported = export.deserialize(bytearray(path.read_bytes()))
        except Exception:  # noqa: BLE001  (unreadable: export again)
            exported = None
    if exported is None:
        exported = export.export(jax.jit(lambda *a: chunk(a[0], a[1], model, n_steps, *a[2:])))(*args)
        try:
            folder.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_bytes(exported.serialize())
            os.replace(tmp, path)
        except OSError:
            pass  # a read-only cache: this process still uses the program
    call = jax.jit(exported.call)
    device = jax.devices()[0]

    def fn(*a):
        # one executable for every chunk: the inputs committed to the device (the first chunk's are not, the
        # later ones, outputs of the program, are) and weak-typed scalars (a state's first time, Δt) made plain
        return call(*jax.device_put(jax.tree.map(_strong, a), device))

    _LOADED[key] = fn
    while len(_LOADED) > _KEEP:
        _LOADED.popitem(last=False)
    return fn
