"""The closed loop: scipy cross-check, quadratures, torque floor, reachability check, flags, CLI, batch."""

from __future__ import annotations

import dataclasses
import io
import json
import math

import certdoc
import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from rich.console import Console
from sim_fixture import gains_certificate

from sim import (
    ClosedLoop,
    SimError,
    control_law,
    prepare,
    reach_times,
    reachability,
    reference,
    run_sweep,
    torque_floor,
)
from sim.__main__ import main
from sim.controllers import baseline_gains
from sim.crosscheck import NumpyLoop, coriolis, joint_reference, mass_matrix
from sim.metrics import mass_tag
from sim.sweep import NPZ_ARRAYS
from verify.gains import gain_law
from verify.model import ArmModel
from verify.spec import DEFAULT_TOML, default_spec


def _spec(**sim):
    s = default_spec()
    return dataclasses.replace(s, simulation=dataclasses.replace(s.simulation, **sim))


SPEC = default_spec()
MODEL = ArmModel(SPEC.arm)
CERT = gains_certificate(SPEC)
GAINS = gain_law(SPEC, CERT)
REFS = {t.name: reference(t, SPEC.arm) for t in SPEC.trajectory}
BASE = {name: baseline_gains(SPEC, MODEL, ref) for name, ref in REFS.items()}
MASSES = np.array(SPEC.arm.masses)


def _loop(spec, controller, traj="circle", gains=GAINS, **kw):
    ref = REFS[traj]
    return ClosedLoop(spec, MODEL, ref, control_law(controller, spec, MODEL, ref, gains, BASE[traj]), **kw)


@pytest.mark.parametrize("controller, traj, scale", [
    ("proposed", "circle", 0.27), ("componentwise", "circle", -0.27), ("vector", "circle", 0.0),
    ("proposed", "figure8", -0.27)])
def test_scipy_bdf_with_numpy_rhs_reproduces_the_casadi_states(controller, traj, scale):
    spec = _spec(rtol=1e-10, atol=1e-10)
    loop = _loop(spec, controller, traj, horizon=0.3)
    masses = MASSES * (1 + scale)
    res = loop.simulate(masses)
    ref = REFS[traj]
    sol = NumpyLoop(spec, ref.trajectory, controller, masses, gains=GAINS, baseline=BASE[traj],
                    q0=ref.q0).solve(loop.tgrid, 1e-10, 1e-10)
    X = np.hstack([res.arrays["q"], res.arrays["qdot"]])
    assert np.abs(X - sol.y.T).max() < 1e-6


@pytest.mark.parametrize("controller", ["proposed", "componentwise", "vector"])
def test_quadratures_agree_with_trapezoidal_integration_of_the_outputs(controller):
    res = _loop(_spec(dt=1e-4), controller, horizon=1.0).simulate(MASSES * 1.27)
    a = res.arrays
    ine = np.trapezoid(np.linalg.norm(a["e"], axis=1), a["t"])
    inu = np.trapezoid(np.linalg.norm(a["u"], axis=1), a["t"])
    assert abs(ine - res.INE) <= 1e-5 * res.INE
    assert abs(inu - res.INU) <= 1e-5 * res.INU


@pytest.mark.parametrize("traj", ["circle", "figure8"])
def test_torque_floor_agrees_with_direct_numpy_evaluation(traj):
    ref = REFS[traj]
    t = np.linspace(0.0, ref.tf, 200001)
    r, rd, rdd = joint_reference(ref.trajectory, SPEC.arm.lengths, t)
    tau = np.array([mass_matrix(SPEC.arm.lengths, r[k, 1], MASSES) @ rdd[k]
                    + coriolis(SPEC.arm.lengths, r[k, 1], rd[k], MASSES) for k in range(t.size)])
    direct = np.trapezoid(np.linalg.norm(tau, axis=1), t)
    assert abs(torque_floor(SPEC, MODEL, ref) - direct) <= 1e-7 * direct


def test_reachability_holds_with_the_gains_and_fails_with_planted_small_gains():
    for scale in SPEC.simulation.mass_scale:
        res = _loop(SPEC, "proposed").simulate(MASSES * (1 + scale))
        a = res.arrays
        check = reachability(a["t"], a["s"], a["sdot"], SPEC.controller.eta, SPEC.controller.delta)
        assert check["checked"] > 0 and check["count"] == 0
    small = gain_law(SPEC, gains_certificate(SPEC, inverse_scale=0.02))
    a = _loop(SPEC, "proposed", gains=small).simulate(MASSES).arrays
    check = reachability(a["t"], a["s"], a["sdot"], SPEC.controller.eta, SPEC.controller.delta)
    assert check["count"] > 0
    assert sum(v["samples"] for v in check["intervals"]) == check["count"]
    first = check["violations"][0]
    k = int(np.searchsorted(a["t"], first["t"]))
    i = first["i"]
    assert abs(a["s"][k, i]) >= SPEC.controller.delta
    assert a["s"][k, i] * a["sdot"][k, i] > -SPEC.controller.eta[i] * abs(a["s"][k, i])


def test_reachability_and_reach_time_on_planted_arrays():
    t = np.linspace(0, 1, 11)
    s = np.column_stack([np.linspace(1, 0, 11), np.full(11, 0.5)])
    sdot = np.column_stack([np.full(11, -1.0), np.full(11, -1.0)])
    sdot[3, 0] = 0.5  # s > 0 growing: a violation
    sdot[7, 1] = -0.001  # |s_i| η = 0.005 > 0.0005: a violation
    out = reachability(t, s, sdot, (0.01, 0.01), delta=0.05)
    assert out["count"] == 2
    assert [(v["i"], v["t"]) for v in out["violations"]] == [(0, t[3]), (1, t[7])]
    assert reach_times(t, s, 0.05) == [pytest.approx(0.95), None]


def test_out_of_box_mass_case_is_flagged():
    spec = dataclasses.replace(_spec(mass_scale=(0.0, 0.4), controllers=("proposed",)),
                               trajectory=SPEC.trajectory[:1])
    sweep = run_sweep(prepare(spec, CERT))
    assert [m["in_certified_box"] for m in sweep.metrics] == [True, False]
    assert [m["name"] for m in sweep.metrics] == ["proposed-circle-p0", "proposed-circle-p40"]


def test_in_box_flag_counts_the_elbow_angle_leaving_the_certified_range(capsys):
    """A run whose masses are in the box but whose q2 leaves the certified range is not "in box"."""
    from sim.__main__ import _table
    from sim.metrics import box_label, run_metrics

    result = _loop(SPEC, "proposed").simulate(MASSES)
    q2 = result.arrays["q"][:, 1]
    assert run_metrics(SPEC, result, 0.0)["in_certified_box"] is True
    # a certified range that holds only part of the elbow angles of the run
    narrow = dataclasses.replace(SPEC, uncertainty=dataclasses.replace(
        SPEC.uncertainty, q2=(float(q2.min()), float(0.5 * (q2.min() + q2.max())))))
    entry = run_metrics(narrow, result, 0.0)
    assert (entry["in_certified_box"], entry["masses_in_box"], entry["q2_in_box"]) == (False, True, False)
    assert box_label(entry) == "no (q2)"
    out_of_both = run_metrics(narrow, result, 0.4)
    assert box_label(out_of_both) == "no (masses, q2)"
    sweep = run_sweep(prepare(_spec(mass_scale=(0.0,), controllers=("componentwise",)), CERT))
    sweep.metrics[0] = entry
    buf = io.StringIO()
    Console(file=buf, width=200).print(_table(sweep))
    assert "NO (Q2)" in buf.getvalue()


@given(st.floats(-10, 10), st.floats(-3.5, 3.5), st.floats(0, 7))
def test_q2_in_box_is_membership_up_to_whole_turns(q, lo, width):
    """Against a direct test: some q + 2πk (|k| ≤ 4) lies in [lo, lo + width]."""
    from sim.metrics import q2_in_box

    hi = lo + width
    spec = dataclasses.replace(SPEC, uncertainty=dataclasses.replace(SPEC.uncertainty, q2=(lo, hi)))
    direct = any(lo <= q + 2 * math.pi * k <= hi for k in range(-4, 5))
    margin = min(abs(q + 2 * math.pi * k - e) for k in range(-4, 5) for e in (lo, hi))
    assume(margin > 1e-9)  # no verdict on rounding at the ends
    assert q2_in_box(spec, np.array([q])) == direct
    assert q2_in_box(spec, np.array([(lo + hi) / 2, q])) == direct  # one sample outside: the run is outside


def test_integrator_failure_says_where_and_why():
    with pytest.raises(SimError, match=r"integrator failed for proposed-circle .* at t = .*CV_TOO_MUCH_WORK"):
        _loop(SPEC, "proposed", max_num_steps=20).simulate(MASSES)


def test_batch_equals_single_runs():
    loop = _loop(SPEC, "vector", horizon=1.0)
    masses = MASSES[None, :] * np.array([[1.0, 1.0], [1.2, 0.8], [0.75, 1.25]])
    batch = loop.simulate_batch(masses, threads=2)
    for k in range(3):
        res = loop.simulate(masses[k])
        # the batch integrates to tf only, the single run through every grid point: different step sequences, so
        # the quadratures agree to a few times the loop's tolerance (1e-8) amplified by the stiff switching
        assert batch["INE"][k] == pytest.approx(res.INE, rel=5e-6)
        assert batch["INU"][k] == pytest.approx(res.INU, rel=5e-6)
        np.testing.assert_allclose(batch["xf"][k], np.r_[res.arrays["q"][-1], res.arrays["qdot"][-1]],
                                   rtol=1e-6, atol=1e-8)


def test_mass_tags():
    assert [mass_tag(s) for s in (0.0, 0.27, -0.27, 0.125)] == ["p0", "p27", "m27", "p12d5"]


@pytest.mark.slow
def test_cli_writes_the_contract_layout_deterministically(tmp_path, capsys):
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(DEFAULT_TOML.replace("mass_scale = [0.0, 0.27, -0.27]", "mass_scale = [0.27, 0.5]")
                         .replace("tf = 5.0", "tf = 1.0"))
    cert = certdoc.write(certdoc.document(), tmp_path / "cert.json")  # a real one: --cert runs verify.check
    outs = []
    for k in range(2):
        out = tmp_path / f"out{k}"
        assert main([str(spec_file), "--out", str(out), "--cert", str(cert)]) == 0
        outs.append(out)
    doc = json.loads((outs[0] / "metrics.json").read_text())
    assert (outs[0] / "metrics.json").read_text() == (outs[1] / "metrics.json").read_text()
    assert len(doc["runs"]) == 12 and {r["trajectory"] for r in doc["reference"]} == {"circle", "figure8"}
    for run in doc["runs"]:
        assert run["in_certified_box"] == (run["mass_scale"] == 0.27)
        for key in ("name", "controller", "trajectory", "mass_scale", "INE", "INU", "peak_torque", "reach_time",
                    "reachability_violations", "violations", "integrator"):
            assert key in run
        with np.load(outs[0] / f"{run['name']}.npz") as z:
            assert set(z.files) == set(NPZ_ARRAYS)
            assert z["ee"].shape == z["ee_ref"].shape == (z["t"].size, 2)
    assert "NO" in capsys.readouterr().out  # the out-of-box runs are flagged in the table


@pytest.mark.parametrize("text, field", [
    (DEFAULT_TOML.replace("radius = 0.5", "radius = 1.5"), "trajectory 'circle'"),
    (DEFAULT_TOML.replace("tf = 5.0", "tf = -1.0", 1), "trajectory[0].tf"),
    (DEFAULT_TOML.replace("rtol", "rtol") + "dt = 0\n", "simulation.dt"),
])
@pytest.mark.slow
def test_cli_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, text, field):
    spec_file = tmp_path / "bad.toml"
    spec_file.write_text(text)
    cert = certdoc.write(certdoc.document(), tmp_path / "cert.json")
    out = tmp_path / "out"
    assert main([str(spec_file), "--out", str(out), "--cert", str(cert)]) == 2
    err = capsys.readouterr().err.strip()
    assert field in err and "\n" not in err and "Traceback" not in err
    assert not out.exists()


def test_certificate_for_another_design_is_refused():
    from verify.spec import spec_to_dict

    other = spec_to_dict(SPEC)
    other["arm"]["masses"] = [10.0, 2.0]
    with pytest.raises(SimError, match=r"certificate.spec.arm = .*another design"):
        prepare(SPEC, {**CERT, "spec": other})
    assert prepare(SPEC, CERT).certificate_sha256 == CERT["sha256"]
    # the formulation only picks one of the certified gain laws: not another design
    other = spec_to_dict(SPEC)
    other["controller"]["formulation"] = "product"
    assert prepare(SPEC, {**CERT, "spec": other}).gains is not None
