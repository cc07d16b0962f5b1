"""The checker re-checks the n-link robust margin from the proof the certificate carries: B̄(s) re-proved over the
box scaled by s from the main partition, x exact; a raised margin, a lowered B̄(s) entry or a bad x is rejected."""

import copy
import dataclasses
import json
from fractions import Fraction

import numpy as np
import pytest

from verify import check, checkchain
from verify.bnb import bound_spec
from verify.certificate import seal
from verify.pipeline import certify_chain
from verify.schema import schema_errors
from verify.spec import load_spec
from verify.xi import SOUND_BOUND, safe_tau

SPEC = "examples/nlink/arm2_vertical.toml"


def small_spec():
    spec = load_spec(SPEC)
    return dataclasses.replace(spec, bounds=dataclasses.replace(spec.bounds, max_boxes=256))


@pytest.fixture(scope="module")
def doc():
    return certify_chain(small_spec())


def resealed(d):
    return seal({k: v for k, v in d.items() if k != "sha256"})


def margin_failures(d, f):
    """The failures of ``d`` with only formulation f's margin claimed (the other's set to 0, which needs no proof:
    one re-proof per test keeps the default run fast), re-sealed."""
    d = copy.deepcopy(d)
    other = next(g for g in SOUND_BOUND if g != f)
    d["max_uncertainty"][other]["margin"] = 0.0
    del d["max_uncertainty"][other]["proof"]
    failures, _ = checkchain.examine(resealed(d), margin=True)
    return [m for m in failures if m.startswith(f"max_uncertainty.{f}")], failures


def test_certificate_carries_a_proof_and_the_checker_re_proves_it(doc, tmp_path, capsys):
    assert schema_errors(doc) == []
    for f in SOUND_BOUND:
        e = doc["max_uncertainty"][f]
        assert e["margin"] > 0 and e["probes"][repr(e["margin"])] == "certified"
        assert len(e["proof"]["upper"]) == 2 and len(e["proof"]["x"]) == 2
    path = tmp_path / "cert.json"
    path.write_text(json.dumps(doc))
    assert check.main([str(path), "--json", "--margin"]) == 0
    answer = json.loads(capsys.readouterr().out)
    assert answer["status"] == "valid" and answer["failures"] == []
    margins = answer["reproof"]["margin"]
    assert set(margins) == set(SOUND_BOUND)
    assert all(m["reproved"] == m["entries"] == 4 for m in margins.values())
    assert "max_uncertainty.margin re-checked (x exact): separated" in answer["line"]
    assert any(c.startswith("max_uncertainty.margin:") for c in answer["checked"])


def test_margin_is_opt_in_and_says_so(doc, tmp_path, capsys):
    path = tmp_path / "cert.json"
    path.write_text(json.dumps(doc))
    assert check.main([str(path), "--json"]) == 0
    answer = json.loads(capsys.readouterr().out)
    assert "margin" not in answer["reproof"]
    assert answer["line"].endswith("max_uncertainty.margin not re-checked (use --margin)")
    assert "max_uncertainty.margin (use --margin)" in answer["not_checked"]


def test_proof_upper_is_above_the_values_attained_in_the_scaled_box(doc):
    """Cross-check by the producer's engine: the attained values (lowers at witnesses) at the margin are below B̄."""
    spec = small_spec()
    e = doc["max_uncertainty"]["product"]
    res = bound_spec(spec, scale=e["margin"], decide=("delta_G_M_o", safe_tau(spec)))
    assert np.all(np.asarray(res.bounds["delta_G_M_o"].lower) <= np.asarray(e["proof"]["upper"]))


@pytest.mark.parametrize("f", ["product", "separated"])
def test_raised_margin_is_rejected(doc, f):
    d = copy.deepcopy(doc)
    d["max_uncertainty"][f]["margin"] *= 1.5  # above a refuted probe: the real sup exceeds B̄ there
    mine, failures = margin_failures(d, f)
    assert mine and all(".proof.upper[" in m and ("refuted" in m or "not re-proved" in m) for m in mine)
    assert all(m.startswith(f"max_uncertainty.{f}") for m in failures)  # nothing else is blamed


@pytest.fixture(scope="module")
def attained(doc):
    """The producer's attained values (lowers at witnesses in the box) of |ΔG·Mo| at the product margin."""
    return np.asarray(bound_spec(small_spec(), scale=doc["max_uncertainty"]["product"]["margin"])
                      .bounds["delta_G_M_o"].lower)


@pytest.mark.parametrize("factor", [pytest.param(1.0, marks=pytest.mark.slow), 0.0])
def test_entry_lowered_to_its_attained_value_is_rejected(doc, attained, factor):
    d = copy.deepcopy(doc)
    i, j = np.unravel_index(int(np.argmax(attained)), attained.shape)
    # x still certifies the smaller B̄: only the re-proof over the scaled box can catch it
    d["max_uncertainty"]["product"]["proof"]["upper"][i][j] = float(attained[i, j]) * factor
    mine, failures = margin_failures(d, "product")
    assert len(mine) == 1 and mine[0].startswith(f"max_uncertainty.product.proof.upper[{i}][{j}]:")
    # exactly attained: the sup is reached (at a corner of the δπ box) and no piece's centre exceeds it, so the
    # checker cannot prove it and says so; lowered to 0: exceeded at the first piece's centre, refuted there
    assert ("not re-proved" if factor == 1.0 else "refuted") in mine[0] and failures == mine


@pytest.mark.parametrize("bad", ["zero", "tiny", "swapped"])
def test_tampered_x_is_rejected(doc, bad):
    d = copy.deepcopy(doc)
    x = d["max_uncertainty"]["product"]["proof"]["x"]
    d["max_uncertainty"]["product"]["proof"]["x"] = {"zero": [x[0], 0.0], "tiny": [v * 1e-9 for v in x],
                                                     "swapped": x[::-1]}[bad]
    A = np.eye(2) * safe_tau(small_spec()) - np.asarray(d["max_uncertainty"]["product"]["proof"]["upper"])
    xs = np.asarray(d["max_uncertainty"]["product"]["proof"]["x"])
    float_ok = bool(np.all(xs > 0) and np.all(A @ xs >= 1 + 1e-9))
    mine, _ = margin_failures(d, "product")
    assert mine and all(m.startswith("max_uncertainty.product.proof.x: not a certificate of") for m in mine)
    assert not float_ok  # a float check agrees: this x certifies nothing


def test_margin_without_proof_and_proof_without_margin_are_rejected(doc):
    d = copy.deepcopy(doc)
    del d["max_uncertainty"]["product"]["proof"]
    d["max_uncertainty"]["separated"]["margin"] = 0.0
    failures, _ = checkchain.examine(resealed(d), margin=True)
    assert any(m.startswith("max_uncertainty.product.margin =") and "no proof stored" in m for m in failures)
    assert any(m.startswith("max_uncertainty.separated.proof: stored for a margin of 0.0") for m in failures)


def test_schema_refuses_a_malformed_proof(doc):
    d = copy.deepcopy(doc)
    d["max_uncertainty"]["product"]["proof"]["extra"] = 1
    assert any("max_uncertainty/product/proof" in m for m in schema_errors(resealed(d)))


@pytest.mark.parametrize("s", [0.3, 1.0, 3.03125, 7.7])
def test_scaled_partition_tiles_the_scaled_box(doc, s):
    """Property: the scaled δπ boxes cover the scaled root (exact), and random points of s·(root) fall in some
    scaled box (an independent float check); the root's faces are rounded outwards, exactly."""
    part = doc["proof"]["partition"]
    q, pi = np.asarray(part["q"]), np.asarray(part["delta_pi"])
    radius = np.asarray(doc["box"]["parameters"]["radius"])
    sc = checkchain.scale_endpoints(pi, s, radius)
    lo_r, hi_r = checkchain.scale_endpoints(np.stack([-radius, radius], -1), s, radius).T
    assert all(Fraction(float(h)) >= Fraction(s) * Fraction(float(r)) for h, r in zip(hi_r, radius, strict=True))
    assert np.array_equal(lo_r, -hi_r)
    root_lo = np.concatenate([[0.0 if part.get("mirror") else doc["box"]["q"][0][0]], lo_r])
    root_hi = np.concatenate([[doc["box"]["q"][0][1]], hi_r])
    lo, hi = np.concatenate([q[..., 0], sc[..., 0]], 1), np.concatenate([q[..., 1], sc[..., 1]], 1)
    assert checkchain.covers(lo, hi, root_lo, root_hi)[0]
    z = np.random.default_rng(5).uniform(root_lo, root_hi, (2000, len(root_lo)))
    inside = np.all((lo[None] <= z[:, None]) & (z[:, None] <= hi[None]), axis=2)
    assert np.all(inside.any(axis=1))
    assert not checkchain.covers(lo[1:], hi[1:], root_lo, root_hi)[0]  # a box removed: not covered
