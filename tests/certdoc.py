"""A whole certificate document for the tests of verify.xi, verify.check, sim and reports, built once per session.

Built with :func:`verify.pipeline.assemble`, as the CLI does, from bounds at a looser tolerance (and, for
:func:`document_with_maxima`, maxima searched on few rays to a coarse tolerance): a real certificate that
``verify.check`` passes, so it can go through ``sim --cert`` and ``reports --cert``.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

from verify.bounds import compute_bounds
from verify.maxunc import max_uncertainty
from verify.pipeline import assemble, paper_bounds
from verify.spec import Spec, default_spec

# Looser than the spec's 1e-6: fast enough for tests, and still sound (only the gap widens).
TEST_REL_TOL = 1e-3


@functools.cache
def bounds_of(spec: Spec, rel_tol: float = TEST_REL_TOL):
    bounds = compute_bounds(spec, rel_tol=rel_tol, abs_tol=rel_tol)
    paper = paper_bounds(spec, rel_tol)
    return bounds, paper


def document(spec: Spec | None = None, max_uncertainty: dict | None = None) -> dict:
    """The sealed certificate of ``spec`` (default: the paper's design)."""
    spec = default_spec() if spec is None else spec
    bounds, paper = bounds_of(spec)
    return assemble(spec, bounds, paper, max_uncertainty)


@functools.cache
def coarse_maxima(spec: Spec | None = None) -> dict:
    """The maximal-uncertainty section of ``spec`` on 3 rays to 1e-2 (real, only coarse)."""
    return max_uncertainty(default_spec() if spec is None else spec, rays=3, tol=1e-2)


def document_with_maxima(spec: Spec | None = None) -> dict:
    """:func:`document` with :func:`coarse_maxima`."""
    return document(spec, coarse_maxima(spec))


def write(doc: dict, path: Path) -> Path:
    """Write ``doc`` as a certificate file; return ``path``."""
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path
