"""CasADi functions compiled to C, cached on disk: the one way :mod:`sim` compiles.

Compiling a closed loop's functions (the integrator's right-hand side, Jacobian and quadratures; the outputs on
the grid) with the system C compiler makes a run several times faster than CasADi's virtual machine, but costs
seconds per loop (1 s of CPU for two joints to 11 s for six, `bench/sim.py`). :func:`compiled` pays that once per
machine:

* **Key**: sha256 of this module's format tag, the CasADi version, the compiler (its path, version and target),
  the flags, and ``Function.serialize()`` of the virtual-machine function (the whole problem: expressions,
  sparsity, the integrator's grid and options). The serialization is the same in every process for the same
  function (``tests/test_compiled.py`` checks it across processes), so equal loops share one entry and any
  change of model, law, reference, tolerance or grid is a new one.
* **Entry**: ``<cache>/compiled/<key>.casadi``: one header line (tag, key, sha256 of the payload, the folder of
  the shared library and the library's sha256) and the compiled function serialized by CasADi with a link to its
  library (``jit_serialize = "link"``), which stays in its own folder ``<cache>/compiled/<key16>-XXXXXXXX/``,
  written once and never changed. An integrator's derived functions can only be handed to CVODES that way:
  CasADi loads them from the library (as ``casadi.external`` functions) when it deserializes the integrator.
  ``<cache>`` is ``$SMC_VERIFY_CACHE``, else ``$XDG_CACHE_HOME/smc-verify``, else ``~/.cache/smc-verify``.
* **Writing** is atomic: the library is compiled in a fresh folder, then the entry is written to a temporary file
  in the same folder and moved into place with :func:`os.replace`; a concurrent process (a Dask worker) sees the
  old entry, no entry, or the whole new one with its whole library, never half a file. (CasADi's ``embed`` mode
  would rewrite the library at its build path on every load, a race between processes: not used.)
* **Size**: after a write, the least recently used entries (a load touches its entry) and their libraries are
  removed while the folder holds more than :data:`MAX_BYTES`, and so are libraries no entry names (an older
  compilation's, after an hour); delete the folder to empty the cache.
* **Loading** checks the header, the key, the payload's and the library's sha256 before CasADi sees a byte, then
  compares the loaded function with the virtual machine's at a seeded random input (for an integrator: its
  right-hand side, Jacobian and quadrature functions). Any failure — no compiler, a corrupt or foreign file, a
  moved cache, a load error, a mismatch — falls back to compiling again, or to the virtual machine; never to a
  different function.

Flags (:data:`FLAGS`): ``-O2 -ffp-contract=off``, no fast-math, and ``-mavx`` where the compiler's host has AVX.
gcc contracts a·b + c into a fused multiply-add by default wherever the target has one (not the x86-64 baseline,
but e.g. aarch64), which changes the last bits; with contraction off every operation rounds as in the virtual
machine, and the C library's sin, cos, tanh are the same calls, so the compiled functions return the virtual
machine's values to the last bit (tested). ``-mavx`` only changes how the same IEEE operations are encoded (VEX;
it enables no fused multiply-add): on x86-64 the C library runs its AVX/FMA variants of sin, cos and tanh, and
legacy-SSE code around those calls pays for every switch between the two encodings (measured on a 6-joint loop,
the same code compiled both ways and timed in turns: the grid outputs 2.3-3.9 → 1.7-1.8 ms, the integration −1 to
−9 %; with ``-mno-vzeroupper`` the grid takes 8.5 ms). Whether the host has AVX is the compiler's own answer
(``-march=native`` predefines ``__AVX__``), and the flags are part of the key, so a cache shared with a machine
without AVX never hands it such a library.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import casadi as ca
import numpy as np

# FLAGS too, computed when first read (module __getattr__)
__all__ = ["BASE_FLAGS", "COMPILER", "Compiled", "build_folder", "cache_dir", "cache_key", "compiled", "flags",
           "integrator", "jit_options"]

COMPILER = "gcc"
BASE_FLAGS = ("-O2", "-ffp-contract=off")
"""The flags on every host; :data:`FLAGS` adds the host's (module docstring)."""
MAX_BYTES = 2 * 2**30
"""The cache's size bound (entries are 1-5 MB: a loop of 2 to 6 joints)."""
_TAG = "smc-verify-compiled-2"
_ORPHAN_AGE = 3600.0  # s: a library folder no entry names is removed after this long (a compilation takes less)
# seeded random inputs at which a compiled function must equal the virtual machine's: one is enough to tell a
# wrong function (a mapped function is compared at each of its points), and a loaded entry pays for each
_PROBES = 1
_RTOL = 1e-12  # how close (relative) it must be; bit-equal is what this compiler gives (tests/test_compiled.py)


class Compiled(NamedTuple):
    """A function and how it was obtained.

    ``how`` is ``"cache"`` (loaded from the cache), ``"compiled"`` (compiled now, and stored unless ``detail``
    says otherwise) or ``"vm"`` (CasADi's virtual machine; ``detail`` says why)."""

    function: ca.Function
    how: str
    detail: str = ""


@functools.cache
def _compiler_id() -> str | None:
    """The C compiler's path, version and target (part of the key), or None when there is none for the JIT."""
    path = shutil.which(COMPILER)
    if path is None or not ca.Importer.has_plugin("shell"):
        return None
    try:
        out = [subprocess.run([path, flag], capture_output=True, text=True, timeout=30, check=True).stdout.strip()
               for flag in ("-dumpfullversion", "-dumpmachine")]
    except (OSError, subprocess.SubprocessError):
        return None
    return " ".join([os.path.realpath(path), *out])


@functools.cache
def _host_flags() -> tuple[str, ...]:
    """``("-mavx",)`` when the compiler says its host has AVX (``-march=native`` predefines ``__AVX__``), else
    ``()`` (another architecture, an old CPU, or a compiler that cannot tell)."""
    path = shutil.which(COMPILER)
    if path is None:
        return ()
    try:
        macros = subprocess.run([path, "-march=native", "-dM", "-E", "-x", "c", os.devnull], capture_output=True,
                                text=True, timeout=30, check=True).stdout.splitlines()
    except (OSError, subprocess.SubprocessError):
        return ()
    return ("-mavx",) if "#define __AVX__ 1" in macros else ()


def flags() -> tuple[str, ...]:
    """The compiler flags: :data:`BASE_FLAGS` and the host's (``-mavx`` where it has AVX)."""
    return BASE_FLAGS + _host_flags()


def __getattr__(name: str):
    # FLAGS asks the compiler about its host: only when it is first needed, not on import
    if name == "FLAGS":
        return flags()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def jit_options() -> dict | None:
    """CasADi options that compile a function with the system C compiler (:data:`FLAGS`), or None when there is
    none. The compiled function serializes with a link to its library (what the cache stores)."""
    if _compiler_id() is None:
        return None
    # the files are removed with the folder they are built in (build_folder); CasADi's own clean-up looks for
    # the sources in the wrong place
    return {"jit": True, "compiler": "shell", "jit_cleanup": False, "jit_temp_suffix": True,
            "jit_serialize": "link",
            "jit_options": {"compiler": COMPILER, "flags": list(flags()), "verbose": False, "cleanup": False}}


@contextlib.contextmanager
def build_folder():
    """Work in a fresh temporary folder while CasADi compiles or loads, and remove it afterwards.

    The JIT writes its C sources into the working directory (the integrator's derived functions ignore the
    compiler's ``directory`` option), and loading a compiled function leaves an empty file there too; a process is
    single-threaded while it builds its loops, so changing its working directory for that moment is safe. A
    loaded shared library stays valid after its file is removed."""
    here = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="smc-verify-jit-") as folder:
        os.chdir(folder)
        try:
            yield folder
        finally:
            os.chdir(here)


def cache_dir() -> Path:
    """Where compiled functions are kept: ``$SMC_VERIFY_CACHE``, ``$XDG_CACHE_HOME/smc-verify`` or
    ``~/.cache/smc-verify``, subfolder ``compiled``."""
    root = os.environ.get("SMC_VERIFY_CACHE")
    if not root:
        xdg = os.environ.get("XDG_CACHE_HOME")
        root = os.path.join(xdg if xdg else os.path.join(os.path.expanduser("~"), ".cache"), "smc-verify")
    return Path(root) / "compiled"


def cache_key(vm: ca.Function) -> str | None:
    """The cache key of the virtual-machine function ``vm`` (module docstring), or None without a compiler."""
    ident = _compiler_id()
    if ident is None:
        return None
    h = hashlib.sha256()
    for part in (_TAG, ca.__version__, ident, " ".join(flags())):
        h.update(part.encode() + b"\0")
    h.update(vm.serialize().encode())
    return h.hexdigest()


def _agree(vm: ca.Function, new: ca.Function, parts: Sequence[str]) -> str:
    """Empty when ``new`` computes what ``vm`` does at :data:`_PROBES` seeded random inputs (each of ``parts``,
    or the function itself), else what differs."""
    rng = np.random.default_rng(0)
    for name in parts or [None]:
        a, b = (vm, new) if name is None else (vm.get_function(name), new.get_function(name))
        if a.n_in() != b.n_in() or a.n_out() != b.n_out() or any(
                a.sparsity_in(i) != b.sparsity_in(i) for i in range(a.n_in())) or any(
                a.sparsity_out(i) != b.sparsity_out(i) for i in range(a.n_out())):
            return f"{a.name()}: another signature"
        for _ in range(_PROBES):
            # positive inputs of order one: masses and inertias that keep the mass matrix positive definite
            args = [ca.DM(a.sparsity_in(i), rng.uniform(0.5, 1.5, a.nnz_in(i))) for i in range(a.n_in())]
            for i, (ya, yb) in enumerate(zip(a.call(args), b.call(args), strict=True)):
                ya, yb = np.asarray(ya.nonzeros()), np.asarray(yb.nonzeros())
                same = (ya == yb) | (np.abs(ya - yb) <= _RTOL * np.abs(ya)) | (np.isnan(ya) & np.isnan(yb))
                if not np.all(same):
                    return f"{a.name()}: output {a.name_out(i)} differs from the virtual machine's"
    return ""


def _digest(folder: Path) -> str:
    """sha256 of the shared libraries in ``folder`` (names and bytes, in name order)."""
    h = hashlib.sha256()
    for lib in sorted(folder.glob("*.so")):
        h.update(lib.name.encode() + b"\0" + lib.read_bytes())
    return h.hexdigest()


def _header(path: Path) -> list[str]:
    """The header fields of the entry ``path`` (tag, key, payload sha256, library folder, library sha256)."""
    with open(path, "rb") as f:
        fields = f.readline().decode("ascii", "replace").rstrip("\n").split(" ")
    if len(fields) != 5 or fields[0] != _TAG or "/" in fields[3] or fields[3] in ("", ".", ".."):
        raise ValueError("not a cache entry of this version")
    return fields


def _read(path: Path, key: str) -> str:
    """The payload of the entry ``path`` after its header, key, payload and library checksums are checked
    (ValueError if not)."""
    head, sep, payload = path.read_bytes().partition(b"\n")
    fields = head.decode("ascii", "replace").split(" ")
    if not sep or len(fields) != 5 or fields[0] != _TAG or fields[1] != key or "/" in fields[3]:
        raise ValueError("not an entry for this key")
    if hashlib.sha256(payload).hexdigest() != fields[2]:
        raise ValueError("checksum mismatch (corrupt file)")
    folder = path.parent / fields[3]
    if not folder.is_dir() or _digest(folder) != fields[4]:
        raise ValueError("library missing or changed (checksum mismatch)")
    return payload.decode()


def _write(path: Path, key: str, payload: str, folder: Path) -> None:
    """Store ``payload`` (linking the library in ``folder``) under ``path`` atomically: a temporary file in the
    same folder, then os.replace. The entry it replaces loses its library."""
    data = payload.encode()
    try:
        old = path.parent / _header(path)[3]
    except (OSError, ValueError):
        old = None
    fd, tmp = tempfile.mkstemp(prefix=f".{key[:16]}-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(f"{_TAG} {key} {hashlib.sha256(data).hexdigest()} {folder.name} {_digest(folder)}\n".encode()
                    + data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    if old is not None and old != folder:  # a process that loaded it keeps its mapped copy
        shutil.rmtree(old, ignore_errors=True)
    _prune(path.parent, keep=path)


def _size(p: Path) -> int:
    """Bytes of a file or of the files in a folder (0 if it is gone)."""
    try:
        return sum(f.stat().st_size for f in p.iterdir()) if p.is_dir() else p.stat().st_size
    except OSError:
        return 0


def _prune(folder: Path, keep: Path | None) -> None:
    """Remove the least recently used entries of ``folder`` (not ``keep``) with their libraries while it holds more
    than :data:`MAX_BYTES`, and library folders no entry names once older than an hour. Whatever another process
    removes meanwhile is simply gone (it compiles again)."""
    entries, named = [], set()
    for p in folder.glob("*.casadi"):
        try:
            lib = folder / _header(p)[3]
            named.add(lib.name)
        except (OSError, ValueError):
            lib = None
        with contextlib.suppress(OSError):
            entries.append((p.stat().st_mtime, _size(p) + (_size(lib) if lib else 0), p, lib))
    now = time.time()
    for d in folder.iterdir():
        with contextlib.suppress(OSError):
            if d.is_dir() and d.name not in named and now - d.stat().st_mtime > _ORPHAN_AGE:
                shutil.rmtree(d, ignore_errors=True)
    total = sum(e[1] for e in entries)
    for _, size, p, lib in sorted(entries, key=lambda e: e[0]):
        if total <= MAX_BYTES:
            break
        if p != keep:
            with contextlib.suppress(OSError):
                p.unlink()
            if lib is not None:
                shutil.rmtree(lib, ignore_errors=True)
            total -= size


@contextlib.contextmanager
def _library_folder(key: str):
    """A new folder in the cache for a compilation's library, the working directory meanwhile; removed unless
    the caller keeps it (``keep[0] = True``), the sources and objects removed either way."""
    try:
        cache = cache_dir()
        cache.mkdir(parents=True, exist_ok=True)
        folder = Path(tempfile.mkdtemp(prefix=f"{key[:16]}-", dir=cache))
    except OSError:  # no writable cache: compile in a temporary folder, not stored
        folder = Path(tempfile.mkdtemp(prefix="smc-verify-jit-"))
    keep = [False]
    here = os.getcwd()
    os.chdir(folder)
    try:
        yield folder, keep
    finally:
        os.chdir(here)
        for f in folder.iterdir():
            if f.suffix != ".so":
                with contextlib.suppress(OSError):
                    f.unlink()
        if not keep[0]:
            shutil.rmtree(folder, ignore_errors=True)


def compiled(vm: ca.Function, build: Callable[[dict], ca.Function], parts: Sequence[str] = ()) -> Compiled:
    """``vm`` compiled to C: from the cache, else ``build(jit_options())`` (stored), else ``vm`` itself.

    Parameters
    ----------
    vm : the function in CasADi's virtual machine (its serialization is the key; its values the reference).
    build : builds the same function with the given JIT options added to its own.
    parts : names of ``vm``'s dependent functions to compare instead of the function itself (an integrator's
        ``dae``, ``daeF``, ``jacF``, ``quadF``: comparing whole runs would cost a run).
    """
    jit, key = jit_options(), cache_key(vm)
    if jit is None or key is None:
        return Compiled(vm, "vm", f"no C compiler ({COMPILER}) for CasADi's JIT")
    path = cache_dir() / f"{key}.casadi"
    why = ""
    if path.exists():
        try:
            payload = _read(path, key)
            with build_folder():
                new = ca.Function.deserialize(payload)
            why = _agree(vm, new, parts)
            if not why:
                with contextlib.suppress(OSError):  # used now: the last to be pruned
                    os.utime(path)
                return Compiled(new, "cache", str(path))
        except (OSError, ValueError, RuntimeError) as exc:  # unreadable, corrupt, foreign, or does not load
            why = _last_line(exc)
    try:
        with _library_folder(key) as (folder, keep):
            new = build(jit)
            payload = new.serialize()
            bad = _agree(vm, new, parts)
            if bad:
                return Compiled(vm, "vm", f"compiled function rejected: {bad}")
            replaced = f"; cache entry replaced ({why})" if why else ""
            try:
                if folder.parent != path.parent:
                    raise OSError(f"{path.parent} is not writable")
                _write(path, key, payload, folder)
            except OSError as exc:  # the library goes with its folder; the loaded copy stays valid
                return Compiled(new, "compiled", f"not stored: {exc}{replaced}")
            keep[0] = True
            return Compiled(new, "compiled", f"{path}{replaced}")
    except RuntimeError as exc:  # the compiler failed or its library did not load
        return Compiled(vm, "vm", f"compilation failed: {_last_line(exc)}")


def _last_line(exc: BaseException) -> str:
    """The last line of an exception's message (CasADi's carry a trace before it), at most 200 characters."""
    text = str(exc).strip()
    return text.splitlines()[-1][:200] if text else type(exc).__name__


def integrator(name: str, dae: dict, grid, opts: dict, compile: bool = True) -> Compiled:
    """A CVODES integrator of ``dae`` from t = 0 over ``grid`` with ``opts``: compiled (:func:`compiled`) when
    ``compile``, else in the virtual machine."""
    vm = ca.integrator(name, "cvodes", dae, 0.0, grid, opts)
    if not compile:
        return Compiled(vm, "vm", "not asked to compile")
    return compiled(vm, lambda jit: ca.integrator(name, "cvodes", dae, 0.0, grid, {**opts, **jit}),
                    parts=vm.get_function())
