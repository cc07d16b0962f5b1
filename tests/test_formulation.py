"""The gains handed to the simulation: the verdict's formulation by default, any one by name, Table I as printed."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
from certdoc import document

from sim import SimError, prepare
from verify.certificate import seal
from verify.check import check_certificate
from verify.gains import gain_law
from verify.model import ArmModel
from verify.paper import PAPER_Q2_FOR_M_O, TABLE1
from verify.spec import default_spec

SPEC = default_spec()


def _with_formulation(spec, f):
    return dataclasses.replace(spec, controller=dataclasses.replace(spec.controller, formulation=f))


@pytest.fixture(scope="module")
def cert():
    return document(SPEC)


@pytest.fixture(scope="module")
def cert_60():
    return document(SPEC.replace_uncertainty(0.6, 0.6))


def test_default_gains_are_those_of_the_formulation_that_decided_the_verdict(cert):
    assert cert["verdict"] == "certified"
    decided = cert["gains"]["decided_by"]
    assert decided == "product" and cert["verdict_reason"].startswith(decided)
    assert cert["gains"]["default_formulation"] == decided
    setup = prepare(SPEC, cert)
    assert setup.gains.formulation == decided and "proposed" in setup.controllers
    np.testing.assert_array_equal(setup.gains.inverse, cert["gains"]["formulations"][decided]["inverse"])
    assert check_certificate(cert) == []


def test_not_certified_runs_the_baselines_only_and_says_why(cert_60):
    spec = SPEC.replace_uncertainty(0.6, 0.6)
    assert cert_60["verdict"] == "not_certified" and cert_60["gains"]["decided_by"] is None
    assert cert_60["gains"]["default_formulation"] is None
    setup = prepare(spec, cert_60)
    assert setup.gains is None and "proposed" not in setup.controllers
    assert set(setup.controllers) == {"componentwise", "vector"}
    assert "not_certified" in setup.skipped["proposed"]
    assert setup.n_runs == 2 * 2 * 3
    assert check_certificate(cert_60) == []


@pytest.mark.parametrize("f", ["paper", "separated", "product"])
def test_every_formulation_stays_selectable(cert, f):
    spec = _with_formulation(SPEC, f)
    entry = cert["gains"]["formulations"][f]
    if entry["feasible"]:
        assert gain_law(spec, cert).formulation == f
    else:
        with pytest.raises(SimError, match=f"gains.formulations.{f}.inverse"):
            prepare(spec, cert)


def test_table1_is_the_paper_design_exactly_as_printed():
    spec = _with_formulation(SPEC, "table1")
    cert = document(spec)
    entry = cert["gains"]["formulations"]["table1"]
    M_o = np.array(ArmModel(spec.arm).M_o([0.0, PAPER_Q2_FOR_M_O]))
    np.testing.assert_allclose(M_o, [[12.0, 1.0], [1.0, 1.0]], rtol=1e-15)  # G of Table I is Mo(π/2)⁻¹
    B = np.abs(np.array(TABLE1["delta_G"])) @ np.abs(M_o)
    np.testing.assert_allclose(entry["B"], B, rtol=1e-15)
    tau = cert["gains"]["tau"]
    np.testing.assert_allclose(np.array(entry["inverse"]) @ (tau * np.eye(2) - B), np.eye(2), atol=1e-12)
    law = gain_law(spec, cert)
    assert law.formulation == "table1"
    np.testing.assert_array_equal(law.M_inv_upper, TABLE1["M_inv_abs"])  # the paper's |M⁻¹|, not the sound one
    assert cert["gains"]["default_formulation"] == "table1" and cert["gains"]["decided_by"] == "product"
    assert check_certificate(cert) == []


def test_table1_is_refused_for_another_design():
    spec = _with_formulation(SPEC.replace_uncertainty(0.2, 0.2), "table1")
    cert = document(spec)
    assert "table1" not in cert["gains"]["formulations"]
    with pytest.raises(SimError, match="gains.formulations.table1: missing"):
        prepare(spec, cert)


@pytest.mark.parametrize("path, value, message", [
    (("gains", "decided_by"), "separated", "gains.decided_by"),
    (("gains", "default_formulation"), "paper", "gains.default_formulation"),
    (("gains", "decided_by"), None, "gains.decided_by"),
])
def test_check_refuses_a_forged_choice_of_gains(cert, path, value, message):
    forged = copy.deepcopy(cert)
    forged[path[0]][path[1]] = value
    failures = check_certificate(seal(forged))
    assert any(message in f for f in failures), failures


def test_check_refuses_a_forged_table1_entry():
    cert = document(_with_formulation(SPEC, "table1"))
    forged = copy.deepcopy(cert)
    forged["gains"]["formulations"]["table1"]["B"][1][1] *= 0.5
    failures = check_certificate(seal(forged))
    assert any("gains.formulations.table1.B[1][1]" in f for f in failures), failures
