"""The paper's Table III against this plant: INU readings, their torque floors, and the report's comparison."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from certdoc import document

from reports.data import SimData
from reports.paper import paper_claims
from sim import prepare, reference, run_sweep, torque_floor
from sim.metrics import INU_READINGS
from verify.model import ArmModel
from verify.paper import TABLE3
from verify.spec import default_spec

SPEC = default_spec()
MODEL = ArmModel(SPEC.arm)
REFS = {t.name: reference(t, SPEC.arm) for t in SPEC.trajectory}


def _trapezoid_floor(ref, reading, n=400_001):
    """The floor by a plain trapezoid on a fine grid: independent of the Gauss-Legendre in sim.metrics."""
    t = np.linspace(0.0, ref.tf, n)
    tau = np.asarray(ref.torque(MODEL).map(n)(t[None, :], np.asarray(SPEC.arm.masses)))
    _, integrand, finish = INU_READINGS[reading]
    return finish(np.trapezoid(integrand(tau), t))


@pytest.mark.parametrize("reading", list(INU_READINGS))
@pytest.mark.parametrize("traj", ["circle", "figure8"])
def test_torque_floor_of_every_reading_matches_a_trapezoid(traj, reading):
    ref = REFS[traj]
    assert torque_floor(SPEC, MODEL, ref, reading=reading) == pytest.approx(_trapezoid_floor(ref, reading), rel=1e-7)


def test_the_printed_INU_cannot_be_the_integral_of_the_norm_on_either_path():
    """43.595 N·m·s is below ∫‖M(r)r̈ + N‖₂ dt of both references at nominal masses; not below the signal 2-norm's."""
    printed = TABLE3["controllers"]["proposed"]["INU"]
    for ref in REFS.values():
        assert torque_floor(SPEC, MODEL, ref, reading="INU") > printed
    assert torque_floor(SPEC, MODEL, REFS[TABLE3["trajectory"]], reading="INU_L2") < printed


@pytest.fixture(scope="module")
def nominal_sweep():
    spec = dataclasses.replace(SPEC, simulation=dataclasses.replace(SPEC.simulation, mass_scale=(0.0,)))
    return run_sweep(prepare(spec, document(SPEC)))


def test_run_quadratures_match_the_output_grid(nominal_sweep):
    for result in nominal_sweep.results:
        t, u = result.arrays["t"], result.arrays["u"]
        assert result.INU_L2 == pytest.approx(np.sqrt(np.trapezoid(np.sum(u * u, axis=1), t)), rel=1e-3)
        assert result.INU == pytest.approx(np.trapezoid(np.linalg.norm(u, axis=1), t), rel=1e-3)


def test_claims_say_which_reading_is_consistent(nominal_sweep):
    sim = SimData(folder=None, metrics=nominal_sweep.document(),
                  runs={m["name"]: r.arrays for m, r in zip(nominal_sweep.metrics, nominal_sweep.results, strict=True)})
    rows = {r[0]: r for r in paper_claims(document(SPEC), sim)}
    literal = rows["Table III as printed, INU read as ∫‖u‖₂ dt"]
    assert "cannot be" in str(literal[3]) and "circle or figure8" in str(literal[3])
    l2 = rows["Table III as printed, INU read as (∫‖u‖₂² dt)^½"]
    assert "consistent" in str(l2[3])
    # the comparison is computed from the runs: the measured proposed INU appears in the finding
    p = next(m for m in sim.run_meta() if m["controller"] == "proposed" and m["trajectory"] == "circle")
    from reports.fmt import num

    assert num(p["INU"]) in literal[2] and num(p["INU_L2"]) in l2[2]
