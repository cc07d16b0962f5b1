"""The whole certificate of a spec: bounds, the three formulations of ξ, maximal uncertainty, sealed."""

from __future__ import annotations

from collections.abc import Callable

from . import maxunc, xi
from .bounds import BOUND_NAMES, BoundsError, box_of, compute_bounds
from .certificate import SCHEMA_VERSION, seal, software_versions
from .paper import PAPER_Q2_FOR_M_O
from .spec import Spec, SpecError, paper_class_violation, spec_sha256, spec_to_dict

__all__ = ["PAPER_Q2_FOR_M_O", "RefutedWithoutCertificate", "assemble", "certify", "certify_chain", "paper_bounds"]



class RefutedWithoutCertificate(BoundsError):
    """The attained values refute every sound formulation (each at a real witness point of the box), but some
    upper bound is unbounded, so no certificate can be written: the verdict is *not certified*; nothing written.

    Attributes: ``lower`` the attained entries L of sup |ΔG Mo| (τI − L fails the M-matrix test), ``witness``
    the n×n points (q2..qn, δπ) where each was attained, ``tau`` the τ of the test.
    """

    def __init__(self, message: str, lower, witness: list, tau: float):
        super().__init__(message)
        self.lower, self.witness, self.tau = lower, witness, tau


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
    if paper_class_violation(spec) is not None:
        return certify_chain(spec, with_max_uncertainty=with_max_uncertainty, rel_tol=rel_tol, progress=progress)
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


def certify_chain(
    spec: Spec,
    *,
    with_max_uncertainty: bool = True,
    rel_tol: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """The certificate of any planar chain (:mod:`verify.chain`, bounds by :mod:`verify.bnb`).

    Layout as the two-link certificate where the quantities are the same (``bounds.<name>`` n×n, ``xi.<f>``,
    ``gains``, ``verdict``), with the sound formulations only (the paper's formulation and Table I exist for the
    paper's arm alone), the box as q ranges and a parameter box, and ``proof.partition``: the boxes that prove
    every upper bound, each with its enclosures.
    """
    import numpy as np

    from . import margin
    from .bnb import bound_certificate
    from .chain import inertia_basis

    if spec.controller.formulation in ("paper", "table1"):
        raise SpecError(f"controller.formulation = {spec.controller.formulation!r}: the paper's formulations exist "
                        "for the paper's two-link arm only (use product or separated, or leave it out)")
    say = progress or (lambda _msg: None)
    say("worst-case bounds over the box (n-link engine)")
    result = bound_certificate(spec, rel_tol=rel_tol, progress=lambda m: say(f"bounds: {m}"))
    infinite = [name for name, b in result.bounds.items() if not np.all(np.isfinite(b.upper))]
    if infinite:  # as the two-link engine: nothing sound to write
        from .bnb import is_m_matrix_bound

        # The attained values (arb lowers at witnesses in the box) need no upper: say so when they refute.
        b = result.bounds[xi.SOUND_BOUND["product"]]
        lower = np.asarray(b.lower, dtype=float)
        tau = xi.safe_tau(spec)
        refuted = bool(np.all(np.isfinite(lower))) and not (is_m_matrix_bound(lower, 1.0)
                                                            and is_m_matrix_bound(lower, tau))
        limit = (f"{', '.join(infinite)} not bounded on every box within max_boxes = {spec.bounds.max_boxes} "
                 "(rho(E) < 1 not proved everywhere)")
        if refuted:
            i, j = np.unravel_index(int(np.argmax(lower)), lower.shape)
            at = ", ".join(f"{float(v):.6g}" for v in np.ravel(b.entries[i][j].witness))
            rho = float(np.max(np.abs(np.linalg.eigvals(lower))))
            raise RefutedWithoutCertificate(
                f"n-link engine: the values attained at witness points of the box refute the product formulation "
                f"and with it the separated one (|dG||Mo| >= |dG Mo|): tau I - L is no nonsingular M-matrix for L "
                f"the attained |dG Mo| (rho(L) = {rho:.6g}, tau = {tau:.6g}; largest entry ({i + 1},{j + 1}) = "
                f"{lower[i, j]:.6g} at (q2..qn, dpi) = ({at})). No certificate is written: {limit}.",
                lower, [[list(map(float, e.witness)) for e in row] for row in b.entries], tau)
        raise BoundsError(f"n-link engine: {limit}: no sound certificate; narrow the q ranges or the box, or raise "
                          "bounds.max_boxes.")
    basis = inertia_basis(spec.arm, spec.uncertainty)
    say("xi: M-matrix and positive-definiteness certificates")
    doc = {
        "schema_version": SCHEMA_VERSION,
        "model": "chain",
        "spec": spec_to_dict(spec),
        "spec_sha256": spec_sha256(spec),
        "box": {"q": [list(map(float, r)) for r in spec.uncertainty.q],
                "parameters": {"names": list(basis.names), "nominal": basis.pi_nominal.tolist(),
                               "radius": basis.pi_radius.tolist()}},
        "bounds": {name: b.to_json() for name, b in result.bounds.items()},
        "proof": {"partition": result.partition.to_json(), "boxes": result.boxes,
                  "rel_tol": result.rel_tol, "seconds": round(result.seconds, 3)},
        **xi.sound_sections(spec, result.bounds),
        "software": software_versions(),
    }
    if with_max_uncertainty:
        say("maximal allowable uncertainty: scaling margin of the whole box")
        tau = xi.safe_tau(spec)  # the search starts at a guess from the main bounds and their witnesses
        doc["max_uncertainty"] = {
            f: margin.scaling_margin(spec, f, progress=say, start=margin.hint(spec, f, result.bounds[b], tau))
            for f, b in xi.SOUND_BOUND.items()}
    return seal(doc)
