"""The n-joint simulation: plant and controllers against Pinocchio, box-exact baseline gains against vertex
enumeration, the torque floor against RNEA, parameter cases and their validation, outputs for n joints."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math

import numpy as np
import pinocchio as pin
import pytest
from pin_loop import PinocchioLoop, quintic
from scipy.integrate import quad, solve_ivp
from sim_fixture import chain_gains_certificate
from test_chain_pinocchio import pinocchio_model

from sim import ClosedLoop, SimError, control_law, prepare, reference, run_sweep, torque_floor, write_outputs
from sim.cases import offsets_in_box, points
from sim.controllers import MAX_VERTEX_PARAMETERS, baseline_gains, box_radii
from sim.metrics import box_label, in_certified_box, run_metrics
from verify.chain import ChainModel
from verify.gains import gain_law
from verify.model import ArmModel
from verify.spec import DEFAULT_TOML, SpecError, Trajectory, default_spec, parse_spec

ARM3 = """
[arm]
gravity = 9.81
[[arm.link]]
length = 0.8
mass = 4.0
com = 0.4
inertia = 0.213333333333
viscous = 0.3
coulomb = 0.2
[[arm.link]]
length = 0.6
mass = 2.0
com = 0.3
inertia = 0.06
viscous = 0.2
coulomb = 0.1
[[arm.link]]
length = 0.4
mass = 1.0
com = 0.2
inertia = 0.0133333333333
viscous = 0.1
coulomb = 0.05
[arm.payload]
mass = 0.5
[uncertainty]
mass = [0.1, 0.1, 0.1]
inertia = [0.1, 0.1, 0.1]
payload = 0.2
friction = [0.2, 0.2, 0.2]
disturbance = [0.5, 0.3, 0.1]
q = [[-3.141592653589793, 3.141592653589793], [-3.141592653589793, 3.141592653589793]]
[controller]
lambda = [5.0, 5.0, 5.0]
eta = [0.01, 0.01, 0.01]
tanh_slope = 1000.0
"""
SIM3 = """
[simulation]
disturbance = "sine"
disturbance_amplitude = [0.4, 0.2, 0.1]
disturbance_frequency = 2.0
"""
SPEC3 = parse_spec(ARM3 + SIM3)
START, END, TF = np.array([0.2, 0.6, -0.4]), np.array([0.9, -0.3, 0.5]), 2.0


def joint_reference(arm, start, end, tf):
    """sim's quintic (minimum-jerk) joint-space reference from ``start`` to ``end``."""
    traj = Trajectory(name="joint", kind="quintic", tf=tf, q_start=tuple(start), q_end=tuple(end))
    return reference(traj, arm)


def sine_reference(arm, offset, amplitude, tf):
    """sim's sines reference r_i = offset_i + amplitude_i sin(2π t/tf) (ṙ_i changes sign at tf/4 and 3tf/4)."""
    n = arm.n
    traj = Trajectory(name="sine", kind="sines", tf=tf, offset=tuple(offset),
                      amplitude=tuple((a,) for a in amplitude), frequency=((1.0 / tf,),) * n, phase=((0.0,),) * n)
    return reference(traj, arm)


REF3 = joint_reference(SPEC3.arm, START, END, TF)


QUINTIC = quintic(START, END, TF)  # r, ṙ, r̈ of REF3 in closed form


@pytest.mark.parametrize("controller", ["proposed", "componentwise"])
def test_three_joint_closed_loop_agrees_with_a_pinocchio_plant_under_solve_ivp(controller):
    spec = dataclasses.replace(SPEC3, simulation=dataclasses.replace(SPEC3.simulation, rtol=1e-10, atol=1e-10))
    model = ChainModel(spec.arm)
    gains = gain_law(spec, chain_gains_certificate(spec))
    base = baseline_gains(spec, model, REF3)
    loop = ClosedLoop(spec, model, REF3, control_law(controller, spec, model, REF3, gains, base), horizon=0.4)
    point = points(spec)[2]  # every parameter at the high end of its box
    offset = np.array([0.05, -0.05, 0.03])
    res = loop.simulate(point, offset=offset)
    peer = PinocchioLoop(spec, point, controller, QUINTIC, gains, np.asarray(base["componentwise"]))
    sol = solve_ivp(peer.rhs, (0.0, 0.4), np.r_[START + offset, np.zeros(3)], method="BDF", t_eval=loop.tgrid,
                    rtol=1e-10, atol=1e-10)
    assert sol.success
    X = np.hstack([res.arrays["q"], res.arrays["qdot"]])
    assert np.abs(X - sol.y.T).max() < 1e-6
    # and the controller output on the grid is the peer's at the same states
    k = loop.tgrid.size // 2
    u = peer.control(loop.tgrid[k], res.arrays["q"][k], res.arrays["qdot"][k])
    np.testing.assert_allclose(res.arrays["u"][k], u, rtol=1e-9, atol=1e-9)


def test_torque_floor_is_the_rnea_inverse_dynamics_with_gravity_and_friction():
    """∫‖τ‖ of RNEA(r, ṙ, r̈) + b∘ṙ + f∘sign(ṙ) by adaptive quadrature split where ṙ changes sign."""
    spec, tf = SPEC3, 2.0
    ref = sine_reference(spec.arm, [0.1, 0.5, -0.3], [0.6, -0.4, 0.5], tf)
    model, data = pinocchio_model(spec.arm)
    n = 3
    b = np.array([k.viscous for k in spec.arm.links])
    f = np.array([k.coulomb for k in spec.arm.links])
    amp = np.array([0.6, -0.4, 0.5])

    def norm_tau(t):
        w = 2 * np.pi / tf
        r = np.array([0.1, 0.5, -0.3]) + amp * np.sin(w * t)
        rd, rdd = amp * w * np.cos(w * t), -amp * w * w * np.sin(w * t)
        return np.linalg.norm(pin.rnea(model, data, r, rd, rdd) + b * rd + f * np.sign(rd))

    direct = quad(norm_tau, 0, tf, points=[tf / 4, 3 * tf / 4], epsabs=0, epsrel=1e-12, limit=500)[0]
    assert n == spec.arm.n
    assert torque_floor(spec, ChainModel(spec.arm), ref) == pytest.approx(direct, rel=1e-9)


def _vertex_maxima(spec, ref, tt):
    """max over t in ``tt`` and every vertex of the box of |τ_i| (n) and of ‖τ‖, by brute force."""
    model = ChainModel(spec.arm)
    torque = ref.torque(model).map(tt.size)
    theta_o = np.concatenate([model.pi_o, model.phi_o])
    radii = box_radii(spec)
    active = np.flatnonzero(radii > 0)
    abs_max, norm_max = np.zeros(spec.arm.n), 0.0
    for signs in itertools.product((-1.0, 1.0), repeat=active.size):
        theta = theta_o.copy()
        theta[active] += radii[active] * np.array(signs)
        tau = np.asarray(torque(tt[None, :], theta[:model.pi_o.size], theta[model.pi_o.size:]))
        abs_max = np.maximum(abs_max, np.abs(tau).max(axis=1))
        norm_max = max(norm_max, float(np.linalg.norm(tau, axis=0).max()))
    return abs_max, norm_max, active.size


@pytest.mark.slow
def test_baseline_gains_are_the_vertex_maxima_of_the_equivalent_control():
    """8 uncertain parameters (masses, inertias, friction): |τ_i| and ‖τ‖ against all 256 vertices."""
    spec = parse_spec(open("examples/nlink/arm2_vertical.toml").read())
    ref = sine_reference(spec.arm, [0.1, 0.4], [0.5, -0.3], 2.0)
    gains = baseline_gains(spec, ChainModel(spec.arm), ref)
    eq = gains["equivalent_control_max"]
    tt = np.linspace(0.0, 2.0, 20001)  # the grid baseline_gains scans, then refines
    abs_max, norm_max, p = _vertex_maxima(spec, ref, tt)
    assert p == 8 <= MAX_VERTEX_PARAMETERS and eq["uncertain_parameters"] == 8
    ours = np.array([eq["abs_tau1"], eq["abs_tau2"]])
    # exact over the box: at least every vertex's grid maximum, and refinement adds only O(grid step²)
    assert np.all(ours >= abs_max * (1 - 1e-12)) and np.all(ours <= abs_max * (1 + 1e-6))
    assert norm_max * (1 - 1e-12) <= eq["norm_tau"] <= norm_max * (1 + 1e-6)
    dbar, eta = np.asarray(spec.uncertainty.disturbance), np.asarray(spec.controller.eta)
    np.testing.assert_allclose(gains["componentwise"], ours + dbar + eta, rtol=1e-15)
    assert gains["vector"] == pytest.approx(eq["norm_tau"] + np.linalg.norm(dbar) + np.linalg.norm(eta), rel=1e-15)


def test_box_maximum_formula_equals_vertex_enumeration_beyond_the_vertex_cap():
    """9 uncertain parameters: max_box |τ_i| = |τ_o,i| + Σ_k Δθ_k |∂τ_i/∂θ_k| equals the 512-vertex maximum at every
    time, and the norm gain is the safe upper bound ‖(max_box |τ_i|)_i‖ ≥ every vertex's ‖τ‖."""
    from sim.controllers import _affine_parts

    spec = parse_spec(ARM3.replace("friction = [0.2, 0.2, 0.2]", "friction = [0.2, 0.0, 0.0]"))
    ref = sine_reference(spec.arm, [0.1, 0.5, -0.3], [0.6, -0.4, 0.5], 2.0)
    tt = np.linspace(0.0, 2.0, 101)
    abs_max, norm_max, p = _vertex_maxima(spec, ref, tt)
    assert p == 9 > MAX_VERTEX_PARAMETERS
    parts, _ = _affine_parts(spec, ChainModel(spec.arm), ref)
    for t in tt[::10]:
        tau_o, D = (np.asarray(v) for v in parts(t))
        box = np.abs(tau_o).ravel() + np.abs(D).sum(axis=1)
        vert, _, _ = _vertex_maxima(spec, ref, np.array([t]))
        np.testing.assert_allclose(box, vert, rtol=1e-12, atol=1e-12)
    gains = baseline_gains(spec, ChainModel(spec.arm), ref)
    eq = gains["equivalent_control_max"]
    ours = np.array([eq[f"abs_tau{i + 1}"] for i in range(3)])
    assert np.all(ours >= abs_max * (1 - 1e-12)) and eq["norm_tau"] >= norm_max
    assert eq["norm_tau"] <= np.linalg.norm(ours) * (1 + 1e-12) and "upper bound" in eq["norm_method"]


def test_paper_baseline_gains_are_the_mass_vertex_maxima_of_the_two_link_model():
    """The paper's arm: the same gains as the four mass vertices of verify.model.ArmModel (the old sizing)."""
    import casadi as ca

    from sim import reference

    spec = default_spec()
    arm_model = ArmModel(spec.arm)
    M, c = np.asarray(spec.arm.masses), np.asarray(spec.uncertainty.mass)
    for traj in spec.trajectory:
        ref = reference(traj, spec.arm)
        t, m = ca.SX.sym("t"), ca.SX.sym("m", 2)
        _, r, rd, rdd = ref.symbolic(t)
        tau = ca.Function("tau", [t, m], [ca.mtimes(arm_model.M(r, m), rdd) + arm_model.N(r, rd, m)])
        tt = np.linspace(0.0, ref.tf, 20001)
        sup = np.zeros(3)
        for a, b in itertools.product((-1, 1), (-1, 1)):
            v = np.asarray(tau.map(tt.size)(tt[None, :], M * (1 + np.array([a, b]) * c)))
            sup = np.maximum(sup, [*np.abs(v).max(axis=1), np.linalg.norm(v, axis=0).max()])
        gains = baseline_gains(spec, ChainModel(spec.arm), ref)
        eq = gains["equivalent_control_max"]
        ours = np.array([eq["abs_tau1"], eq["abs_tau2"], eq["norm_tau"]])
        assert np.all(ours >= sup * (1 - 1e-12)) and np.all(ours <= sup * (1 + 1e-6))


def test_default_cases_paper_mass_scales_and_box_corners_elsewhere():
    paper = points(default_spec())
    assert [p.name for p in paper] == ["p0", "p27", "m27"]
    np.testing.assert_array_equal(paper[1].masses(), np.array([10.0, 1.0]) * 1.27)
    cases = points(SPEC3)
    assert [p.name for p in cases] == ["nominal", "low", "high"]
    model = ChainModel(SPEC3.arm)
    unc = SPEC3.uncertainty
    rel = np.array([*unc.mass, *unc.inertia, unc.payload])
    np.testing.assert_allclose(cases[1].pi, model.pi_o * (1 - rel), rtol=1e-15)
    np.testing.assert_allclose(cases[2].phi, model.phi_o * (1 + np.r_[unc.friction, unc.friction]), rtol=1e-15)
    assert all(offsets_in_box(SPEC3, p.offsets) for p in cases)


def test_named_cases_and_what_leaves_the_box():
    text = ARM3 + SIM3 + """
[[simulation.case]]
name = "heavy-payload"
payload = 0.5
[[simulation.case]]
name = "light"
mass = [-0.05, -0.1, -0.1]
friction = [0.2, -0.2, 0.0]
"""
    spec = parse_spec(text)
    heavy, light = points(spec)
    assert (heavy.name, light.name) == ("heavy-payload", "light")
    assert heavy.pi[-1] == pytest.approx(0.75) and not offsets_in_box(spec, heavy.offsets)
    assert offsets_in_box(spec, light.offsets)
    assert light.phi[3] == pytest.approx(0.2 * 1.2) and light.phi[1] == pytest.approx(0.2 * 0.8)
    assert not in_certified_box(spec, heavy) and in_certified_box(spec, light)
    # the angles: q3 outside a narrowed range is named
    narrow = dataclasses.replace(spec, uncertainty=dataclasses.replace(spec.uncertainty, q=((-3.0, 3.0), (0.0, 1.0))))
    q = np.column_stack([np.zeros(5), np.full(5, 0.5), np.linspace(0.5, 1.5, 5)])
    assert not in_certified_box(narrow, light, q) and in_certified_box(narrow, light, q[:2])


@pytest.mark.parametrize("extra, field", [
    ('[[simulation.case]]\nname = "a b"\n', "simulation.case[0].name"),
    ('[[simulation.case]]\nname = "a"\nmass = [0.1]\n', "simulation.case[0].mass"),
    ('[[simulation.case]]\nname = "a"\nmass = [-1.5, 0.0]\n', "simulation.case[0].mass[0]"),
    ('[[simulation.case]]\nname = "a"\nfriction = [0.1, "x"]\n', "simulation.case[0].friction[1]"),
    ('[[simulation.case]]\nname = "a"\nspeed = 1\n', "simulation.case[0].speed"),
    ('[[simulation.case]]\nmass = [0.1, 0.1]\n', "simulation.case[0].name"),
    ('[[simulation.case]]\nname = "a"\n[[simulation.case]]\nname = "a"\n', "simulation.case[1].name"),
    ('disturbance_amplitude = [0.1, 0.1, 0.1]\n', "simulation.disturbance_amplitude"),
    ('noise_q = [0.1]\n', "simulation.noise_q"),
    ('componentwise_gain = [1.0, 2.0, 3.0]\n', "simulation.componentwise_gain"),
    ('coulomb_smoothing = 0.0\n', "simulation.coulomb_smoothing"),
])
def test_case_and_per_joint_settings_are_validated_with_one_line(extra, field, tmp_path, capsys):
    text = DEFAULT_TOML + extra
    with pytest.raises(SpecError) as exc:
        parse_spec(text)
    assert str(exc.value).startswith(field) and "\n" not in str(exc.value)
    from sim.__main__ import main

    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main([str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {field}") and "\n" not in err and not (tmp_path / "out").exists()


def test_the_paper_design_keeps_its_hash_and_defaults():
    """New settings are written only when set: the paper's certificates stay this design's."""
    from verify.spec import spec_sha256, spec_to_dict

    doc = spec_to_dict(default_spec())
    assert "case" not in doc["simulation"] and "coulomb_smoothing" not in doc["simulation"]
    assert doc["simulation"]["disturbance_amplitude"] == [0.0, 0.0]
    assert spec_sha256(default_spec()) == spec_sha256(parse_spec(DEFAULT_TOML + "coulomb_smoothing = 0.01\n"))
    assert spec_sha256(default_spec()) != spec_sha256(parse_spec(DEFAULT_TOML + "coulomb_smoothing = 0.02\n"))


def test_three_joint_sweep_writes_per_joint_outputs(tmp_path):
    spec = dataclasses.replace(SPEC3, simulation=dataclasses.replace(SPEC3.simulation, dt=2e-3))
    setup = prepare(spec, chain_gains_certificate(spec), refs={"joint": REF3})
    sweep = run_sweep(setup)
    write_outputs(sweep, tmp_path)
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["n_joints"] == 3 and len(doc["runs"]) == 9
    names = [r["name"] for r in doc["runs"]]
    assert names[:3] == ["proposed-joint-nominal", "proposed-joint-low", "proposed-joint-high"]
    for run in doc["runs"]:
        for key in ("peak_torque", "reach_time", "total_variation"):
            assert len(run[key]) == 3
        assert set(run["pi"]) == {"m1", "m2", "m3", "I1", "I2", "I3", "m_payload"} and len(run["phi"]) == 6
        assert "mass_scale" not in run and run["in_certified_box"] and box_label(run) == "yes"
        with np.load(tmp_path / f"{run['name']}.npz") as z:
            for key in ("q", "qdot", "r", "e", "s", "sdot", "u", "K"):
                assert z[key].shape == (z["t"].size, 3), key
            assert z["ee"].shape == z["ee_ref"].shape == (z["t"].size, 2)
            # the tip follows the chain's forward kinematics of q
            tip = ChainModel(spec.arm).tip.map(z["t"].size)(z["q"].T)
            np.testing.assert_allclose(z["ee"], np.asarray(tip).T, atol=1e-12)
        # started on the reference (s = 0), the proposed law keeps every |s_i| inside the layer δ against the
        # sine disturbance (the gains are the stand-in's, sampled)
        if run["controller"] == "proposed":
            assert run["reachability_checked"] == 0 and run["reach_time"] == [0.0] * 3
    assert math.isfinite(doc["reference"][0]["INU"])


def test_integrator_failure_on_a_chain_names_the_case():
    spec = SPEC3
    model = ChainModel(spec.arm)
    law = control_law("componentwise", spec, model, REF3, None)
    loop = ClosedLoop(spec, model, REF3, law, max_num_steps=10)
    with pytest.raises(SimError, match=r"componentwise-joint at case 'low' at t = .*CV_TOO_MUCH_WORK"):
        loop.simulate(points(spec)[1])


@pytest.mark.slow
def test_cli_runs_the_baselines_when_the_certificate_cannot_be_computed(tmp_path, capsys):
    """A chain whose bounds cannot be proved within one box: `proposed` is skipped with the reason, exit 0."""
    from sim.__main__ import main

    path = tmp_path / "arm.toml"
    path.write_text(open("examples/nlink/arm2_vertical.toml").read() + """
[bounds]
max_boxes = 1

[[trajectory]]
name = "circle"
kind = "circle"
center = [0.9, 0.6]
radius = 0.2
tf = 1.0
start = [1.0, 0.7]
""")
    assert main([str(path), "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "proposed: not run: certificate undecided" in " ".join(out.split())
    doc = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert doc["n_joints"] == 2 and doc["certificate_verdict"] is None
    assert doc["skipped"]["proposed"].startswith("not run: certificate undecided")
    circle = [r for r in doc["runs"] if r["trajectory"] == "circle"]  # (the example's own references run too)
    assert [r["name"] for r in circle] == [f"{c}-circle-{k}" for c in ("componentwise", "vector")
                                          for k in ("nominal", "low", "high")]
    assert {r["controller"] for r in doc["runs"]} == {"componentwise", "vector"}
    for run in circle:  # started off the path: each |s_i| is reached in finite time, and it is reported
        assert run["reachability_checked"] > 0 and all(t is not None and t > 0 for t in run["reach_time"])


def test_named_cases_on_the_paper_arm_replace_the_mass_scales():
    spec = parse_spec(DEFAULT_TOML + '[[simulation.case]]\nname = "heavy"\nmass = [0.2, 0.2]\n'
                      '[[simulation.case]]\nname = "tilted"\nmass = [0.2, -0.1]\n')
    heavy, tilted = points(spec)
    assert (heavy.name, heavy.mass_scale, tilted.mass_scale) == ("heavy", 0.2, None)
    np.testing.assert_allclose(tilted.masses(), [12.0, 0.9], rtol=1e-15)
    assert in_certified_box(spec, heavy) and in_certified_box(spec, tilted)
    outside = parse_spec(DEFAULT_TOML + '[[simulation.case]]\nname = "x"\nmass = [0.3, 0.0]\n')
    assert not in_certified_box(outside, points(outside)[0])


def test_a_disturbance_beyond_its_bound_or_noise_leaves_the_certified_box():
    """SPEC3's sine (amplitudes 0.4, 0.2, 0.1 ≤ the bound 0.5, 0.3, 0.1) is covered; more, or any noise, is not."""
    model = ChainModel(SPEC3.arm)
    point = points(SPEC3)[0]
    for sim, covered, label in [({}, True, "yes"),
                                ({"disturbance_amplitude": (0.4, 0.2, 0.2)}, False, "no (disturbance)"),
                                ({"noise_q": (1e-6, 0.0, 0.0)}, False, "no (noise)")]:
        spec = dataclasses.replace(SPEC3, simulation=dataclasses.replace(SPEC3.simulation, **sim))
        law = control_law("componentwise", spec, model, REF3, None)
        result = ClosedLoop(spec, model, REF3, law, horizon=0.05).simulate(point)
        entry = run_metrics(spec, result)
        assert (entry["in_certified_box"], box_label(entry)) == (covered, label)


def test_vertices_option_adds_every_box_vertex_and_is_capped():
    spec = parse_spec(DEFAULT_TOML + "vertices = true\n")
    pts = points(spec)
    assert [p.name for p in pts] == ["p0", "p27", "m27", "vtx-ll", "vtx-lh", "vtx-hl", "vtx-hh"]
    M, c = np.array([10.0, 1.0]), 0.27
    np.testing.assert_allclose([p.masses() for p in pts[3:]], [M * (1 + c * np.array(s))
                                                              for s in ((-1, -1), (-1, 1), (1, -1), (1, 1))])
    assert all(offsets_in_box(spec, p.offsets) for p in pts[3:])
    five = (ARM3.replace("friction = [0.2, 0.2, 0.2]\n", "").replace("payload = 0.2\n", "")
            .replace("inertia = [0.1, 0.1, 0.1]", "inertia = [0.1, 0.1, 0.0]"))
    six = parse_spec(five + "[simulation]\nvertices = true\n")
    assert len(points(six)) == 3 + 2**5
    # masses, inertias, payload and one friction offset per joint (b_i and f_i move together): 10 parameters
    with pytest.raises(SpecError, match=r"^simulation.vertices = true: the box has 2\^10 vertices .* more than 64"):
        parse_spec(ARM3 + "[simulation]\nvertices = true\n")
    with pytest.raises(SpecError, match=r"^simulation.vertices = 1: expected true or false"):
        parse_spec(DEFAULT_TOML + "vertices = 1\n")
