"""The whole certificate of a spec: bounds, the three formulations of ξ, maximal uncertainty, sealed."""

from __future__ import annotations

import math
from collections.abc import Callable

from . import maxunc, xi
from .bounds import BOUND_NAMES, box_of, compute_bounds
from .certificate import SCHEMA_VERSION, seal, software_versions
from .spec import Spec, require_paper_class, spec_sha256, spec_to_dict

__all__ = ["PAPER_Q2_FOR_M_O", "assemble", "certify", "paper_bounds"]

#: The paper computes Mo (and G = Mo⁻¹) at q2 = π/2 (Section III, step 2).
PAPER_Q2_FOR_M_O = math.pi / 2


def paper_bounds(spec: Spec, rel_tol: float | None = None) -> dict:
    """The bounds the paper's procedure uses: ‖ΔG‖₂ with Mo frozen at q2 = π/2 (Section III, step 2).

    The procedure needs the maximiser only, not a sound bound; Mo(π/2) + δM(q2) can be singular in a large
    box, and then the maximiser found is where it nearly is (no BoundsError for an unbounded sup).
    """
    return compute_bounds(spec, ["delta_G_norm2"], q2_for_M_o=PAPER_Q2_FOR_M_O, require_finite=False,
                          rel_tol=rel_tol, abs_tol=rel_tol)


def assemble(spec: Spec, bounds: dict, paper_bounds: dict, max_uncertainty: dict | None = None) -> dict:
    """The sealed certificate document from computed bounds (and, optionally, the maximal uncertainty)."""
    doc = {
        "schema_version": SCHEMA_VERSION,
        "spec": spec_to_dict(spec),
        "spec_sha256": spec_sha256(spec),
        "box": box_of(spec).to_json(),
        "bounds": {name: b.to_json() for name, b in bounds.items()},
        **xi.certify(spec, bounds, paper_bounds),
        "software": software_versions(),
    }
    if max_uncertainty is not None:
        doc["max_uncertainty"] = max_uncertainty
    return seal(doc)


def certify(
    spec: Spec,
    *,
    with_max_uncertainty: bool = True,
    rel_tol: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Compute and seal the certificate document of ``spec`` (layout: ``verify/certificate.schema.json``).

    Parameters
    ----------
    spec : Spec
    with_max_uncertainty : bool
        Also compute the maximal allowable uncertainty of each formulation (the slowest part).
    rel_tol : float, optional
        Override the spec's bound tolerances (relative and absolute); looser is still sound, only the gaps widen.
    progress : callable, optional
        Called with a short message at each stage.
    """
    require_paper_class(spec)  # SpecError until the n-link engine lands
    say = progress or (lambda _msg: None)
    say("worst-case bounds over the box")
    tol = {"rel_tol": rel_tol, "abs_tol": rel_tol}
    bounds = compute_bounds(spec, BOUND_NAMES, progress=lambda n: say(f"bounds: {n}"), **tol)
    say("paper procedure (Mo at q2 = pi/2)")
    paper = paper_bounds(spec, rel_tol)
    say("xi: M-matrix and positive-definiteness certificates")
    mu = None
    if with_max_uncertainty:
        say("maximal allowable uncertainty")
        mu = maxunc.max_uncertainty(spec, progress=progress is not None)
    return assemble(spec, bounds, paper, mu)
