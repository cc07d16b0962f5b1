"""A whole certificate document for the tests of verify.xi and verify.check, built once per session.

Built with :func:`verify.pipeline.assemble`, as the CLI does, from bounds at a looser tolerance.
"""

from __future__ import annotations

import functools

from verify.bounds import compute_bounds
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
