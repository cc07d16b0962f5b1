"""verify.check: independent re-verification; every hand edit of a number fails, with or without a new hash."""

import copy
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from certdoc import document
from hypothesis import given, settings
from hypothesis import strategies as st

from verify.bounds import evaluate
from verify.certificate import seal
from verify.check import PointMassArm, check_certificate, main
from verify.spec import default_spec


@pytest.fixture(scope="module")
def doc():
    return document()


def test_valid_certificate_passes(doc, tmp_path, capsys):
    assert check_certificate(doc) == []
    path = tmp_path / "certificate.json"
    path.write_text(json.dumps(doc))
    assert main([str(path)]) == 0
    assert capsys.readouterr().out.startswith("valid:")


def test_not_certified_certificate_passes():
    d = document(default_spec().replace_uncertainty(0.6, 0.6))
    assert check_certificate(d) == []


def _scale(path, factor):
    def edit(d):
        obj = d
        for k in path[:-1]:
            obj = obj[k]
        obj[path[-1]] = obj[path[-1]] * factor
    return edit


def _set(path, value):
    def edit(d):
        obj = d
        for k in path[:-1]:
            obj = obj[k]
        obj[path[-1]] = value
    return edit


EDITS = {
    "upper below the value": _scale(["bounds", "delta_G_M_o", "upper", 1, 0], 0.999),
    "upper raised": _scale(["bounds", "abs_delta_G_abs_M_o", "upper", 0, 0], 1.001),
    "lower above the value": _scale(["bounds", "M_inv", "lower", 1, 1], 1.0001),
    "norm upper lowered": _scale(["bounds", "delta_G_norm2", "upper"], 0.99),
    "witness moved out": _set(["bounds", "delta_G", "witness", 0, 0, 0], 3.0),
    "xi entry": _scale(["xi", "product", "matrix", 0, 0], 1.0 + 1e-15),
    "certificate x shrunk": _scale(["xi", "product", "m_matrix", "x", 1], 0.9),
    "B of product": _scale(["xi", "product", "B", 1, 0], 0.5),
    "paper B": _scale(["xi", "paper", "B", 0, 1], 1.01),
    "paper dG": _scale(["paper_procedure", "delta_G", 1, 1], 1.001),
    "verdict flipped": _set(["verdict"], "not_certified"),
    "holds flipped": _set(["xi", "separated", "m_matrix", "holds"], True),
    "pd flipped": _set(["xi", "paper", "symmetric_pd", "holds"], True),
    "tau raised": _set(["gains", "tau"], 0.9950547536867306),
    "gains inverse": _scale(["gains", "formulations", "product", "inverse", 1, 0], 1.001),
    "feasible flipped": _set(["gains", "formulations", "separated", "feasible"], True),
    "box widened": _scale(["box", "delta_m1", 1], 1.5),
    "spec mass": _set(["spec", "arm", "masses", 0], 11.0),
}


@pytest.mark.parametrize("name", sorted(EDITS))
def test_hand_edit_fails_with_and_without_new_hash(doc, name):
    bad = copy.deepcopy(doc)
    EDITS[name](bad)
    assert any(f.startswith("sha256 does not match") for f in check_certificate(bad))
    bad.pop("sha256")
    resealed = seal(bad)
    failures = check_certificate(resealed)
    assert failures and not any(f.startswith("sha256 does not match") for f in failures), failures


def test_cli_exit_codes(doc, tmp_path, capsys):
    bad = copy.deepcopy(doc)
    bad["xi"]["product"]["m_matrix"]["x"][0] = 1e-3
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(bad))
    assert main([str(p)]) == 1
    out = capsys.readouterr().out.splitlines()
    assert out and all(line.startswith("invalid: ") for line in out)
    assert main([str(tmp_path / "missing.json")]) == 2
    (tmp_path / "junk.json").write_text("{not json")
    assert main([str(tmp_path / "junk.json")]) == 2
    (tmp_path / "nan.json").write_text('{"a": NaN}')
    assert main([str(tmp_path / "nan.json")]) == 2
    (tmp_path / "list.json").write_text("[1, 2]")
    assert main([str(tmp_path / "list.json")]) == 1  # readable, but not a certificate
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 3 and all(line.startswith("unreadable: ") for line in err)


def test_check_imports_neither_casadi_nor_cvxpy():
    code = ("import sys, verify.check; bad = [m for m in ('casadi', 'cvxpy') if m in sys.modules]; "
            "sys.exit(1 if bad else 0)")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


@settings(max_examples=30, deadline=None)
@given(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(0.0, math.pi))
def test_independent_model_matches_casadi(u1, u2, q2):
    spec = default_spec()
    x = [u1 * 10.0, u2 * 1.0, q2]
    arm = PointMassArm(spec.arm.lengths, spec.arm.masses)
    for frozen in (None, math.pi / 2):
        mats = arm.matrices(x, q2_for_M_o=frozen)
        for name in ("delta_G", "M_inv", "delta_G_M_o", "abs_delta_G_abs_M_o"):
            ref = np.asarray(evaluate(spec, name, x, q2_for_M_o=frozen))
            ours = np.array([[float(v.mid()) for v in row] for row in mats[name]])
            assert np.allclose(ours, ref, rtol=1e-9, atol=1e-12), name
        ref = evaluate(spec, "delta_G_norm2", x, q2_for_M_o=frozen)
        assert float(mats["delta_G_norm2"].mid()) == pytest.approx(ref, rel=1e-9, abs=1e-12)


def test_forged_low_bounds_resealed_are_refuted_on_the_grid(doc):
    """A bound edited below the worst case fails even with a fresh hash: the grid of the box exceeds it."""
    bad = copy.deepcopy(doc)
    bad["bounds"]["delta_G_M_o"]["upper"] = [[1e-7, 0.0], [1e-6, 1e-6]]
    failures = check_certificate(seal({k: v for k, v in bad.items() if k != "sha256"}))
    assert any("delta_G_M_o" in f and "exceeded at x" in f for f in failures)


def test_spec_edited_to_a_larger_box_is_refuted(doc):
    bad = copy.deepcopy(doc)
    bad["spec"]["uncertainty"]["mass"] = [0.6, 0.6]
    bad["box"]["delta_m1"], bad["box"]["delta_m2"] = [-6.000000000000001, 6.000000000000001], [-0.6, 0.6]
    failures = check_certificate(seal({k: v for k, v in bad.items() if k != "sha256"}))
    assert any("exceeded at x" in f for f in failures)


def test_rederive_confirms_an_honest_certificate_and_rejects_a_lowered_bound(doc):
    from verify.check import rederive

    assert rederive(doc) == []
    bad = copy.deepcopy(doc)
    up, lo = bad["bounds"]["M_inv"]["upper"][1][1], bad["bounds"]["M_inv"]["lower"][1][1]
    bad["bounds"]["M_inv"]["upper"][1][1] = lo + 0.5 * (up - lo) * 1e-3  # still above every attained value
    assert any("M_inv[1][1]" in f and "not confirmed" in f for f in rederive(bad))


def test_tau_below_rounding_is_refused(doc):
    """A smaller τ would make designs look refuted; the checker pins τ to tanh(slope·δ) within rounding."""
    bad = copy.deepcopy(doc)
    bad["gains"]["tau"] = 0.9
    failures = check_certificate(seal({k: v for k, v in bad.items() if k != "sha256"}))
    assert any("below tanh" in f for f in failures)
