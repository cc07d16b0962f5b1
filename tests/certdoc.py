"""A whole certificate document for the tests of verify.xi and verify.check, built once per session.

The lead's CLI assembles the same top-level keys; this helper keeps the tests independent of the CLI.
"""

from __future__ import annotations

import functools
import math

from verify.bounds import box_of, compute_bounds
from verify.certificate import SCHEMA_VERSION, seal, software_versions
from verify.spec import Spec, default_spec, spec_sha256, spec_to_dict
from verify.xi import certify

# Looser than the spec's 1e-6: fast enough for tests, and still sound (only the gap widens).
TEST_REL_TOL = 1e-3


@functools.cache
def bounds_of(spec: Spec, rel_tol: float = TEST_REL_TOL):
    bounds = compute_bounds(spec, rel_tol=rel_tol, abs_tol=rel_tol)
    paper = compute_bounds(spec, ["delta_G_norm2"], q2_for_M_o=math.pi / 2, rel_tol=rel_tol, abs_tol=rel_tol)
    return bounds, paper


def document(spec: Spec | None = None, extra: dict | None = None) -> dict:
    """The sealed certificate of ``spec`` (default: the paper's design)."""
    spec = default_spec() if spec is None else spec
    bounds, paper = bounds_of(spec)
    doc = {
        "schema_version": SCHEMA_VERSION,
        "spec": spec_to_dict(spec),
        "spec_sha256": spec_sha256(spec),
        "box": box_of(spec).to_json(),
        "bounds": {name: b.to_json() for name, b in bounds.items()},
        **certify(spec, bounds, paper),
        **(extra or {}),
        "software": software_versions(),
    }
    return seal(doc)
