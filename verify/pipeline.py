"""The whole certificate of a spec: bounds, the three formulations of ξ, maximal uncertainty, sealed."""

from __future__ import annotations

import math
from collections.abc import Callable

from . import xi
from .bounds import BOUND_NAMES, box_of, compute_bounds
from .certificate import SCHEMA_VERSION, seal, software_versions
from .spec import Spec, spec_sha256, spec_to_dict

__all__ = ["PAPER_Q2_FOR_M_O", "certify"]

#: The paper computes Mo (and G = Mo⁻¹) at q2 = π/2 (Section III, step 2).
PAPER_Q2_FOR_M_O = math.pi / 2


def certify(
    spec: Spec,
    *,
    with_max_uncertainty: bool = True,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Compute and seal the certificate document of ``spec`` (layout: ``verify/certificate.schema.json``).

    Parameters
    ----------
    spec : Spec
    with_max_uncertainty : bool
        Also compute the maximal allowable uncertainty of each formulation (the slowest part).
    progress : callable, optional
        Called with a short message at each stage.
    """
    say = progress or (lambda _msg: None)
    say("worst-case bounds over the box")
    bounds = compute_bounds(spec, BOUND_NAMES, progress=lambda n: say(f"bounds: {n}"))
    say("paper procedure (Mo at q2 = pi/2)")
    paper_bounds = compute_bounds(spec, ["delta_G_norm2"], q2_for_M_o=PAPER_Q2_FOR_M_O)
    say("xi: M-matrix and positive-definiteness certificates")
    sections = xi.certify(spec, bounds, paper_bounds)
    doc = {
        "schema_version": SCHEMA_VERSION,
        "spec": spec_to_dict(spec),
        "spec_sha256": spec_sha256(spec),
        "box": box_of(spec).to_json(),
        "bounds": {name: b.to_json() for name, b in bounds.items()},
        **sections,
        "software": software_versions(),
    }
    if with_max_uncertainty:
        say("maximal allowable uncertainty")
        from . import maxunc  # noqa: PLC0415 (imported late: the slowest part, often skipped)

        doc["max_uncertainty"] = maxunc.max_uncertainty(spec, progress=progress is not None)
    return seal(doc)
