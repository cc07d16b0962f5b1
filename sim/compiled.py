"""CasADi functions compiled to C, cached on disk: the one way :mod:`sim` compiles.

Compiling a closed loop's functions (the integrator's right-hand side, Jacobian and quadratures; the outputs on
the grid) with the system C compiler makes a run several times faster than CasADi's virtual machine, but costs
seconds per loop (about 1 s for three joints, 8 s for six). :func:`compiled` pays that once per machine:

* **Key**: sha256 of this module's format tag, the CasADi version, the compiler (its path, version and target),
  the flags, and ``Function.serialize()`` of the virtual-machine function (the whole problem: expressions,
  sparsity, the integrator's grid and options). The serialization is the same in every process for the same
  function (``tests/test_compiled.py`` checks it across processes), so equal loops share one entry and any
  change of model, law, reference, tolerance or grid is a new one.
* **Entry**: ``<cache>/compiled/<key>.casadi``: one header line (tag, key, sha256 of the payload) and the
  compiled function serialized by CasADi with its shared library embedded (``jit_serialize = "embed"``). An
  integrator's derived functions can only be handed to CVODES that way: CasADi loads them (as
  ``casadi.external`` functions of the embedded library) when it deserializes the integrator.
  ``<cache>`` is ``$SMC_VERIFY_CACHE``, else ``$XDG_CACHE_HOME/smc-verify``, else ``~/.cache/smc-verify``.
* **Writing** is atomic: a temporary file in the same folder, then :func:`os.replace`; a concurrent process (a
  Dask worker) sees the old entry, no entry, or the whole new one, never half a file.
* **Size**: after a write, the least recently used entries (a load touches its entry) are removed while the
  folder holds more than :data:`MAX_BYTES`; delete the folder to empty the cache.
* **Loading** checks the header, the key and the payload's sha256 before CasADi sees a byte, then compares the
  loaded function with the virtual machine's at a seeded random input (for an integrator: its right-hand side,
  Jacobian and quadrature functions). Any failure — no compiler, a corrupt or foreign file, a load error, a
  mismatch — falls back to compiling again, or to the virtual machine; never to a different function.

Flags: ``-O2 -ffp-contract=off``, no fast-math. gcc contracts a·b + c into a fused multiply-add by default
wherever the target has one (not the x86-64 baseline, but e.g. aarch64), which changes the last bits; with
contraction off every operation rounds as in the virtual machine, and the C library's sin, cos, tanh are the
same calls, so the compiled functions return the virtual machine's values to the last bit (tested).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import casadi as ca
import numpy as np

__all__ = ["COMPILER", "FLAGS", "Compiled", "build_folder", "cache_dir", "cache_key", "compiled", "integrator",
           "jit_options"]

COMPILER = "gcc"
FLAGS = ("-O2", "-ffp-contract=off")
MAX_BYTES = 2 * 2**30
"""The cache's size bound (entries are 1-5 MB: a loop of 2 to 6 joints)."""
_TAG = "smc-verify-compiled-1"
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


def jit_options() -> dict | None:
    """CasADi options that compile a function with the system C compiler (:data:`FLAGS`), or None when there is
    none. The compiled function serializes with its library embedded (what the cache stores)."""
    if _compiler_id() is None:
        return None
    # the files are removed with the folder they are built in (build_folder); CasADi's own clean-up looks for
    # the sources in the wrong place
    return {"jit": True, "compiler": "shell", "jit_cleanup": False, "jit_temp_suffix": True,
            "jit_serialize": "embed",
            "jit_options": {"compiler": COMPILER, "flags": list(FLAGS), "verbose": False, "cleanup": False}}


@contextlib.contextmanager
def build_folder():
    """Work in a fresh temporary folder while CasADi compiles or loads, and remove it afterwards.

    The JIT writes its C sources into the working directory (the integrator's derived functions ignore the
    compiler's ``directory`` option), and loading an embedded library leaves a file there too; a process is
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
    for part in (_TAG, ca.__version__, ident, " ".join(FLAGS)):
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


def _read(path: Path, key: str) -> str:
    """The payload of the entry ``path`` after its header, key and checksum are checked (ValueError if not)."""
    data = path.read_bytes()
    head, sep, payload = data.partition(b"\n")
    fields = head.decode("ascii", "replace").split(" ")
    if not sep or len(fields) != 3 or fields[0] != _TAG or fields[1] != key:
        raise ValueError("not an entry for this key")
    if hashlib.sha256(payload).hexdigest() != fields[2]:
        raise ValueError("checksum mismatch (corrupt file)")
    return payload.decode()


def _write(path: Path, key: str, payload: str) -> None:
    """Store ``payload`` under ``path`` atomically (a temporary file in the same folder, then os.replace)."""
    data = payload.encode()
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{key[:16]}-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(f"{_TAG} {key} {hashlib.sha256(data).hexdigest()}\n".encode() + data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _prune(path.parent, keep=path)


def _prune(folder: Path, keep: Path) -> None:
    """Remove the least recently used entries of ``folder`` (not ``keep``) while it holds more than
    :data:`MAX_BYTES`. An entry another process removes meanwhile is simply gone (it compiles again)."""
    entries = []
    for p in folder.glob("*.casadi"):
        with contextlib.suppress(OSError):
            st = p.stat()
            entries.append((st.st_mtime, st.st_size, p))
    total = sum(size for _, size, _ in entries)
    for _, size, p in sorted(entries):
        if total <= MAX_BYTES:
            break
        if p != keep:
            with contextlib.suppress(OSError):
                p.unlink()
            total -= size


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
        with build_folder():
            new = build(jit)
            # the embedded library is read from the build folder: serialize before it goes
            payload = new.serialize()
    except RuntimeError as exc:  # the compiler failed or its library did not load
        return Compiled(vm, "vm", f"compilation failed: {_last_line(exc)}")
    bad = _agree(vm, new, parts)
    if bad:
        return Compiled(vm, "vm", f"compiled function rejected: {bad}")
    replaced = f"; cache entry replaced ({why})" if why else ""
    try:
        _write(path, key, payload)
    except OSError as exc:
        return Compiled(new, "compiled", f"not stored: {exc}{replaced}")
    return Compiled(new, "compiled", f"{path}{replaced}")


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
