"""The certificate document: canonical JSON, its hash, atomic writing and reading.

The hash is SHA-256 over the canonical JSON (sorted keys, no spaces, ASCII, no NaN) of every field but
``sha256`` itself. Floats are written with Python's shortest round-trip repr, so a reader recovers exactly the
binary64 numbers that were certified; :mod:`verify.check` re-checks them as exact rationals.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = [
    "SCHEMA_VERSION",
    "canonical_json",
    "certificate_hash",
    "seal",
    "write_atomic",
    "write_certificate",
    "load_certificate",
    "read_json",
    "JSONReadError",
    "MAX_JSON_DEPTH",
    "software_versions",
    "undecided_maxima",
    "maximum_text",
    "frontier_text",
    "ray_directions",
]

SCHEMA_VERSION = "1.0"


def canonical_json(obj: Any) -> str:
    """The canonical text that is hashed: sorted keys, compact separators, ASCII, finite floats only."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def certificate_hash(doc: dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON of ``doc`` without its ``sha256`` field."""
    body = {k: v for k, v in doc.items() if k != "sha256"}
    return hashlib.sha256(canonical_json(body).encode("ascii")).hexdigest()


def seal(doc: dict[str, Any]) -> dict[str, Any]:
    """Return ``doc`` with its ``sha256`` set."""
    out = dict(doc)
    out["sha256"] = certificate_hash(out)
    return out


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: str | Path, text: str | bytes) -> None:
    """Write ``text`` (or bytes) to ``path`` atomically: a temporary file in the same folder, fsync, rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb" if isinstance(text, bytes) else "w",
                       **({} if isinstance(text, bytes) else {"encoding": "utf-8"})) as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the mode open() would
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_certificate(path: str | Path, doc: dict[str, Any]) -> None:
    """Seal ``doc`` if needed and write it atomically, indented for people (the hash does not depend on it)."""
    if "sha256" not in doc:
        doc = seal(doc)
    write_atomic(path, json.dumps(doc, indent=1, sort_keys=True, ensure_ascii=False, allow_nan=False) + "\n")


MAX_JSON_DEPTH = 32
"""Deepest nesting of arrays and objects accepted in an input JSON file (a certificate is 5 deep)."""


class JSONReadError(ValueError):
    """A JSON input that cannot be used; the message is one line: the file and why."""


def _too_deep(obj: Any, limit: int) -> bool:
    """Whether ``obj`` nests deeper than ``limit``; iterative, so that it cannot itself overflow the stack."""
    stack = [(obj, 0)]
    while stack:
        cur, depth = stack.pop()
        if isinstance(cur, dict | list):
            if depth >= limit:
                return True
            stack.extend((v, depth + 1) for v in (cur.values() if isinstance(cur, dict) else cur))
    return False


def read_json(path: str | Path) -> Any:
    """Read a JSON input file (a regular file of at most 64 MiB), refusing what no writer of this project produces.

    Refused with :class:`JSONReadError` (one line): an unreadable file, invalid JSON or UTF-8, ``NaN`` /
    ``Infinity`` and numbers that overflow binary64 (``1e400``), integers of more than 18 digits, and
    nesting deeper than :data:`MAX_JSON_DEPTH` (the parser recurses; a 5000-deep array would overflow it).
    """

    def finite(text: str) -> float:
        value = float(text)
        if not math.isfinite(value):
            raise JSONReadError(f"{path}: number {text[:40]} is not a finite binary64 number")
        return value

    def no_constant(name: str) -> Any:
        raise JSONReadError(f"{path}: non-finite number {name}")

    def small_int(text: str) -> int:
        if len(text.lstrip("-")) > 18:  # no count or index this project writes comes near 10^18
            raise JSONReadError(f"{path}: integer {text[:12]}... ({len(text.lstrip('-'))} digits) is too large")
        return int(text)

    from .inputs import JSON_MAX_BYTES, InputFileError, read_text

    try:
        doc = json.loads(read_text(path, JSON_MAX_BYTES), parse_float=finite, parse_int=small_int,
                         parse_constant=no_constant)
    except JSONReadError:
        raise
    except InputFileError as exc:
        raise JSONReadError(str(exc)) from None
    except RecursionError:
        raise JSONReadError(f"{path}: not valid JSON: nested too deeply") from None
    except ValueError as exc:  # JSONDecodeError
        raise JSONReadError(f"{path}: not valid JSON: {str(exc).splitlines()[0][:100]}") from None
    if _too_deep(doc, MAX_JSON_DEPTH):
        raise JSONReadError(f"{path}: nested deeper than {MAX_JSON_DEPTH} levels")
    return doc


def load_certificate(path: str | Path) -> dict[str, Any]:
    """Read a certificate file with :func:`read_json` (no checking of the content: that is :mod:`verify.check`)."""
    return read_json(path)


NUMERICAL_PACKAGES = ("casadi", "cvxpy", "clarabel", "numpy", "scipy", "python-flint", "mpmath", "sympy")


def software_versions(dists=NUMERICAL_PACKAGES) -> dict[str, str]:
    """Versions of Python and of the packages ``dists`` (default: those the result depends on)."""
    out = {"python": platform.python_version()}
    for dist in dists:
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def undecided_maxima(entry: dict[str, Any]) -> set[str]:
    """Which maxima of one formulation's ``max_uncertainty`` entry are certified lower bounds only.

    Names as in the entry: ``uniform``, ``uniform_tau``, ``incremental``, ``frontier[k]``. From
    ``undecided_at``; a certificate without it (older) that says ``undecided`` marks them all.
    """
    if "undecided_at" in entry:
        return set(entry["undecided_at"])
    if entry.get("undecided"):
        return {"uniform", "uniform_tau", "incremental", *(f"frontier[{k}]" for k in range(len(entry["frontier"])))}
    return set()


def maximum_text(entry: dict[str, Any], key: str, fmt=lambda v: f"{v:.4f}") -> str:
    """A maximum as printed: ``fmt(value)``, or ``≥ fmt(value) (undecided above)`` when the search above it
    was undecided (the value is certified, the maximum may be larger): never a plain number then."""
    text = fmt(entry[key])
    return f"≥ {text} (undecided above)" if key in undecided_maxima(entry) else text


def frontier_text(entry: dict[str, Any]) -> str:
    """The number of frontier points, and how many of them are undecided above."""
    n = len(entry["frontier"])
    k = sum(1 for name in undecided_maxima(entry) if name.startswith("frontier["))
    return f"{n} ({k} undecided above)" if k else str(n)


def ray_directions(rays: int) -> list[tuple[float, float]]:
    """Directions d (max_i d_i = 1) of the frontier rays, angles evenly spaced in [0, π/2], both axes included
    (one ray: the diagonal). Part of the certificate's layout (``max_uncertainty.<f>.frontier[k]`` lies on
    ray k): :mod:`verify.maxunc` searches along these and :mod:`verify.check` re-checks what it found."""
    angles = [math.pi / 4] if rays == 1 else [k * (math.pi / 2) / (rays - 1) for k in range(rays)]
    out = []
    for a in angles:
        cs, sn = math.cos(a), math.sin(a)
        m = max(cs, sn)
        out.append((cs / m, sn / m))
    return out
