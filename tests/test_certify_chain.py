"""verify.pipeline.certify_chain: the certificate of a planar chain, checked against Pinocchio and exact algebra."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
from test_chain_pinocchio import crba, pinocchio_model

from verify import margin
from verify.exact import check_m_certificate, exact_float, exact_inverse, shifted_identity_minus
from verify.gains import gain_law
from verify.pipeline import certify, certify_chain
from verify.spec import SpecError, load_spec

SPEC_PATH = "examples/nlink/arm2_vertical.toml"


def _small(spec, boxes=1500):
    return dataclasses.replace(spec, bounds=dataclasses.replace(spec.bounds, max_boxes=boxes))


@functools.cache
def _doc():
    return certify_chain(_small(load_spec(SPEC_PATH)), with_max_uncertainty=False)


def _quantities(arm, q_rel, pi_o, pi):
    q = np.concatenate([[0.3], q_rel])  # M does not depend on q1
    Mo = crba(*pinocchio_model(arm, pi_o), q)
    M = crba(*pinocchio_model(arm, pi), q)
    dG = np.linalg.inv(M) - np.linalg.inv(Mo)
    return {"M_inv": np.abs(np.linalg.inv(M)), "delta_G": np.abs(dG), "delta_G_M_o": np.abs(dG @ Mo),
            "abs_delta_G_abs_M_o": np.abs(dG) @ np.abs(Mo)}


def test_chain_certificate_bounds_hold_at_random_points_by_pinocchio():
    spec, doc = load_spec(SPEC_PATH), _doc()
    assert doc["model"] == "chain" and doc["verdict"] == "certified"
    names = doc["box"]["parameters"]["names"]
    full = {"m1": 0, "m2": 1, "I1": 2, "I2": 3, "m_payload": 4}
    arm = spec.arm
    pi_o = np.array([*arm.masses, *(k.inertia for k in arm.links), arm.payload.mass])
    radius = np.zeros(5)
    radius[[full[n] for n in names]] = doc["box"]["parameters"]["radius"]
    q_box = np.array(doc["box"]["q"])
    rng = np.random.default_rng(5)
    for trial in range(300):
        q_rel = rng.uniform(q_box[:, 0], q_box[:, 1])
        u = rng.choice([-1.0, 1.0], 5) if trial % 2 else rng.uniform(-1, 1, 5)
        values = _quantities(arm, q_rel, pi_o, pi_o + u * radius)
        for name, v in values.items():
            assert np.all(v <= np.array(doc["bounds"][name]["upper"]) * (1 + 1e-12)), (name, q_rel, u)
    # the lower bounds are attained: Pinocchio at each witness reaches them (to float rounding)
    for name in values:
        b = doc["bounds"][name]
        for i in range(2):
            for j in range(2):
                w = np.array(b["witness"][i][j])
                pi = pi_o.copy()
                pi[[full[n] for n in names]] += w[len(q_box):]
                got = _quantities(arm, w[:len(q_box)], pi_o, pi)[name][i, j]
                assert got == pytest.approx(b["lower"][i][j], rel=1e-9, abs=1e-12)


def test_chain_certificate_algebra_is_exact():
    doc = _doc()
    tau = doc["gains"]["tau"]
    for f, e in doc["xi"].items():
        name = {"product": "delta_G_M_o", "separated": "abs_delta_G_abs_M_o"}[f]
        assert e["B"] == doc["bounds"][name]["upper"]
        assert e["tau"]["matrix"] == exact_float(shifted_identity_minus(e["B"], tau))
        if e["tau"]["m_matrix"]["holds"]:
            assert check_m_certificate(shifted_identity_minus(e["B"], tau), e["tau"]["m_matrix"]["x"])[0]
            inv = doc["gains"]["formulations"][f]["inverse"]
            assert inv == exact_float(exact_inverse(shifted_identity_minus(e["B"], tau)))
    assert doc["gains"]["decided_by"] == "product" and "paper" not in doc["xi"]
    # the gain law of the chain certificate is n×n and accounts for the whole mismatch
    law = gain_law(load_spec(SPEC_PATH), doc)
    K, phi = law.evaluate(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))
    d = np.array(load_spec(SPEC_PATH).uncertainty.disturbance)
    assert np.all(phi[0] >= np.array(doc["gains"]["M_inv_upper"]) @ d)  # at rest the disturbance alone remains


def test_chain_dispatch_and_the_paper_formulations_are_refused():
    spec = load_spec(SPEC_PATH)
    with pytest.raises(SpecError, match="controller.formulation = 'paper'"):
        certify(dataclasses.replace(spec, controller=dataclasses.replace(spec.controller, formulation="paper")))


@pytest.mark.slow
def test_margin_brackets_certified_and_not():
    spec = _small(load_spec(SPEC_PATH), 800)
    m = margin.scaling_margin(spec, "product", tol=0.25)
    assert m["margin"] >= 1.0  # the design itself is certified
    assert margin.probe(spec, "product", m["margin"]) == "certified"
    assert m["above_status"] in ("refuted", "undecided", "limit") and m["above"] - m["margin"] <= 0.25


def test_an_unproved_box_gives_no_certificate():
    """Where ρ(Ē) < 1 is not proved on some box within the budget, nothing sound can be written: BoundsError
    (the CLI prints UNDECIDED and exits 1, as for the two-link engine)."""
    from verify.bounds import BoundsError

    spec = _small(load_spec("examples/nlink/arm4.toml"), 2)
    with pytest.raises(BoundsError, match="not bounded on every box"):
        certify_chain(spec, with_max_uncertainty=False)


def _family_text(n: int, max_boxes: int) -> str:
    """bench/scale.py's family (rods, payload, gravity, ±10 % masses and inertias, ±20 % payload, full q ranges)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent.parent / "bench"))
    from scale import family_text

    return family_text(n, max_boxes)


@pytest.mark.slow
def test_refuted_by_attained_values_is_not_certified_without_a_certificate(tmp_path):
    """The 5-link family: some uppers stay unbounded within 300 boxes, but the values attained at real points
    refute (sampled ρ ≈ 1.5): the answer is NOT CERTIFIED (exit 1) with the witness, and nothing is written.
    Each attained entry is re-evaluated with Pinocchio at its witness: it is a value the box attains."""
    import subprocess
    import sys

    from verify.chain import inertia_basis
    from verify.exact import m_matrix_test
    from verify.pipeline import RefutedWithoutCertificate
    from verify.spec import parse_spec

    path = tmp_path / "family5.toml"
    path.write_text(_family_text(5, 300))
    spec = parse_spec(path.read_text(), str(path))
    with pytest.raises(RefutedWithoutCertificate) as info:
        certify_chain(spec, with_max_uncertainty=False)
    exc = info.value
    L = np.asarray(exc.lower, dtype=float)
    assert not m_matrix_test(shifted_identity_minus(L.tolist(), exc.tau))[0]  # exact rationals
    basis = inertia_basis(spec.arm, spec.uncertainty)
    full = list(basis.names)
    pi_o = basis.pi_nominal
    assert len(full) == 11  # five masses, five inertias, the payload: all uncertain, all kept
    for i in range(5):
        for j in range(5):
            if L[i, j] <= 0:
                continue
            w = np.asarray(exc.witness[i][j])
            q_rel, dpi = w[:4], w[4:]
            assert np.all(np.abs(dpi) <= basis.pi_radius * (1 + 1e-15))
            value = _quantities(spec.arm, q_rel, pi_o, pi_o + dpi)["delta_G_M_o"][i, j]
            assert L[i, j] <= value * (1 + 1e-9) + 1e-12, (i, j, L[i, j], value)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "verify.bounds", str(path), "--check", "--no-max-uncertainty",
                           "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 1 and proc.stdout.startswith("NOT CERTIFIED: ") and proc.stdout.count("\n") == 1
    assert not (out / "certificate.json").exists() and "Traceback" not in proc.stderr
