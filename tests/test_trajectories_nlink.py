"""References for n joints: the joint-space profiles against their closed forms, task space with the orientation held
against independent differential kinematics, the refusals, the certified q ranges and the default reference."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from sim import SimError, reference
from sim.crosscheck import path_derivatives
from sim.trajectories import outside_q_ranges, q_range_excursions
from verify.spec import (
    SpecError,
    Trajectory,
    default_spec,
    load_spec,
    spec_from_dict,
    spec_sha256,
    spec_to_dict,
)

HERE = Path(__file__).parent.parent / "examples" / "nlink"
ARM2V, ARM3, ARM4 = (load_spec(HERE / f) for f in ("arm2_vertical.toml", "arm3.toml", "arm4.toml"))


def _fk(lengths, r: np.ndarray) -> np.ndarray:
    """Tip positions (N, 2) of joint angles r (N, n), as complex numbers: Σ_j L_j exp(i θ_j)."""
    z = (np.asarray(lengths)[None, :] * np.exp(1j * np.cumsum(r, axis=1))).sum(axis=1)
    return np.column_stack([z.real, z.imag])


def test_quintic_is_its_closed_form_and_at_rest_at_both_ends():
    traj = Trajectory(name="move", kind="quintic", tf=2.0, q_start=(0.1, -0.4, 0.7, 0.0),
                      q_end=(1.3, 0.2, -0.5, 0.9))
    ref = reference(traj, ARM4.arm)
    t = np.linspace(0.0, 2.0, 101)
    s, tf = t / 2.0, 2.0
    dq = np.subtract(traj.q_end, traj.q_start)[None, :]
    got = ref.evaluate(t)
    assert np.abs(got["r"] - (np.array(traj.q_start) + dq * (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None])).max() < 1e-14
    assert np.abs(got["rdot"] - dq * ((30 * s**2 - 60 * s**3 + 30 * s**4) / tf)[:, None]).max() < 1e-13
    assert np.abs(got["rddot"] - dq * ((60 * s - 180 * s**2 + 120 * s**3) / tf**2)[:, None]).max() < 1e-12
    ends = ref.evaluate([0.0, 2.0])
    assert np.abs(ends["rdot"]).max() < 1e-15 and np.abs(ends["rddot"]).max() < 1e-13
    assert np.array_equal(ref.q0, traj.q_start) and ref.min_sin_q2 is None
    assert np.abs(got["p"] - _fk(ARM4.arm.lengths, got["r"])).max() < 1e-14


def test_sines_are_their_closed_form():
    traj = ARM3.trajectory[0]
    assert traj.kind == "sines"
    ref = reference(traj, ARM3.arm)
    t = np.linspace(0.0, traj.tf, 301)
    want = {k: np.zeros((t.size, 3)) for k in ("r", "rdot", "rddot")}
    for i in range(3):
        want["r"][:, i] = traj.offset[i]
        for a, f, ph in zip(traj.amplitude[i], traj.frequency[i], traj.phase[i], strict=True):
            w = 2 * math.pi * f
            want["r"][:, i] += a * np.sin(w * t + ph)
            want["rdot"][:, i] += a * w * np.cos(w * t + ph)
            want["rddot"][:, i] -= a * w * w * np.sin(w * t + ph)
    got = ref.evaluate(t)
    for k, tol in (("r", 1e-14), ("rdot", 1e-13), ("rddot", 1e-12)):
        assert np.abs(got[k] - want[k]).max() < tol, k
    assert np.allclose(ref.q0, want["r"][0], rtol=0, atol=1e-15)


def _jacobians(lengths, r, rdot):
    """J (2, n) of the tip and its time derivative J̇, by hand: ∂tip/∂q_k = Σ_{j≥k} L_j (−sin θ_j, cos θ_j)."""
    theta, omega = np.cumsum(r), np.cumsum(rdot)
    n = r.size
    J, Jd = np.zeros((2, n)), np.zeros((2, n))
    for k in range(n):
        for j in range(k, n):
            L = lengths[j]
            J[:, k] += L * np.array([-math.sin(theta[j]), math.cos(theta[j])])
            Jd[:, k] += L * omega[j] * np.array([-math.cos(theta[j]), -math.sin(theta[j])])
    return J, Jd


TASK = [
    (ARM3, ARM3.trajectory[1]),
    (ARM3, Trajectory(name="eight", kind="figure8", center=(0.8, 0.5), length=0.2, width=0.2, tf=4.0,
                      start=(0.95, 0.5), orientation=0.4)),
    (ARM4, Trajectory(name="c4", kind="circle", center=(0.35, -0.1), radius=0.1, tf=5.0, start=(0.45, -0.1),
                      orientation=-math.pi / 2, hold=(0.3,), elbow="negative")),
]


@pytest.mark.parametrize("spec,traj", TASK, ids=lambda v: getattr(v, "name", ""))
def test_task_space_holds_the_orientation_and_solves_the_differential_kinematics(spec, traj):
    """FK(r) = p; Σ r = orientation and q4..qn = hold; ṙ and r̈ (AD through the IK) solve the square systems
    [J; 1ᵀ; E] ṙ = [ṗ; 0; 0] and [J; 1ᵀ; E] r̈ = [p̈ − J̇ ṙ; 0; 0], with ṗ, p̈ hand-derived (sim.crosscheck)."""
    n, lengths = spec.arm.n, spec.arm.lengths
    ref = reference(traj, spec.arm)
    t = np.linspace(0.0, traj.tf, 97)
    got = ref.evaluate(t)
    p, dp, ddp = path_derivatives(traj, t)
    assert np.abs(_fk(lengths, got["r"]) - p).max() < 1e-13 and np.abs(got["p"] - p).max() < 1e-15
    assert np.abs(got["r"].sum(axis=1) - traj.orientation).max() < 1e-13
    if n > 3:
        assert np.abs(got["r"][:, 3:] - np.array(traj.hold)[None, :]).max() == 0
    sign = 1 if traj.elbow == "positive" else -1
    assert np.all(sign * got["r"][:, 1] > 0) and np.all(sign * got["r"][:, 1] < math.pi)
    for k in range(t.size):
        J, Jd = _jacobians(lengths, got["r"][k], got["rdot"][k])
        A = np.vstack([J, np.ones((1, n)), np.eye(n)[3:]])
        rdot = np.linalg.solve(A, np.r_[dp[k], np.zeros(n - 2)])
        rddot = np.linalg.solve(A, np.r_[ddp[k] - Jd @ got["rdot"][k], np.zeros(n - 2)])
        assert np.abs(got["rdot"][k] - rdot).max() < 1e-11
        assert np.abs(got["rddot"][k] - rddot).max() < 1e-10
    # the arm starts at rest at the IK of `start`, on the same branch, q1 within π of r1(0)
    assert np.abs(_fk(lengths, ref.q0[None, :])[0] - traj.start).max() < 1e-13
    assert abs(ref.q0.sum() - traj.orientation) < 1e-13 and abs(ref.q0[0] - got["r"][0, 0]) < math.pi


def test_task_space_refusals_name_the_trajectory_in_one_line():
    # the wrist (tip − (L3, 0)) at up to |(1.2, 0.3)| + 0.2 = 1.44 from the base, beyond L1 + L2 = 1.4
    far = dataclasses.replace(ARM3.trajectory[1], center=(1.6, 0.3), start=(1.4, 0.3))
    start = dataclasses.replace(ARM3.trajectory[1], start=(2.0, 0.0))
    # wrist at the base's distance |L1 - L2| = 0.2 at some point: the elbow singularity (sin q2 = 0)
    # the wrist's circle tangent to the outer boundary L1 + L2 = 1.4: |cos q2| reaches 1 (to rounding)
    sing = dataclasses.replace(ARM3.trajectory[1], center=(0.4 + 1.1, 0.0), radius=0.3, start=(1.2, 0.0))
    for traj, match in ((far, "leaves the workspace"), (start, "unreachable"),
                        (sing, "elbow singularity|leaves the workspace")):
        with pytest.raises(SimError, match=match) as info:
            reference(traj, ARM3.arm)
        msg = str(info.value)
        assert "\n" not in msg and "'circle'" in msg and "wrist point" in msg, msg


def _with(spec, **table):
    data = spec_to_dict(spec)
    data["trajectory"] = [{"name": "r", "tf": 5.0, **table}]
    return spec_from_dict(data)


SINES3 = {"kind": "sines", "offset": [0, 0, 0], "amplitude": [[0.1], [0.1], [0.1]], "frequency": [[1], [1], [1]]}
CIRCLE = {"kind": "circle", "center": [0.9, 0.3], "radius": 0.2, "start": [1.1, 0.3]}


@pytest.mark.parametrize("spec,table,needle", [
    (ARM3, CIRCLE, "trajectory[0].orientation = null: a task-space reference of 3 links holds"),
    (ARM4, {**CIRCLE, "orientation": 0.0}, "trajectory[0].hold = null"),
    (ARM4, {**CIRCLE, "orientation": 0.0, "hold": [0.1, 0.2]}, "trajectory[0].hold = [0.1, 0.2]: expected 1"),
    (ARM2V, {**CIRCLE, "orientation": 0.0}, "trajectory[0].orientation = 0.0: with 2 links"),
    (ARM3, {**CIRCLE, "orientation": 0.0, "hold": [0.1]}, "trajectory[0].hold = [0.1]: no joints beyond q3"),
    (ARM3, {**SINES3, "offset": [0, 0]}, "trajectory[0].offset = [0.0, 0.0]: expected 3 entries"),
    (ARM3, {**SINES3, "frequency": [[1], [1, 2], [1]]}, "trajectory[0].frequency[1] = [1.0, 2.0]: expected 1"),
    (ARM3, {**SINES3, "amplitude": [[0.1] * 9] * 3, "frequency": [[1] * 9] * 3}, "at most 8 tones"),
    (ARM3, {**SINES3, "frequency": [[1], [600], [1]]}, "trajectory[0].frequency[1][0] = 600.0: at or above"),
    (ARM3, {**SINES3, "center": [0, 0]}, "trajectory[0].center = [0.0, 0.0]: not a key of a sines reference"),
    (ARM3, {**SINES3, "elbow": "negative"}, "trajectory[0].elbow = \"negative\": a joint-space reference"),
    (ARM3, {"kind": "quintic", "q_start": [0, 0, 0]}, "trajectory[0].q_end = null: a quintic reference needs"),
    (ARM3, {**SINES3, "kind": "spiral"}, "trajectory[0].kind = \"spiral\": must be one of"),
    (ARM3, {**SINES3, "amplitude": [[0.1], [-0.1], [0.1]]}, "trajectory[0].amplitude[1][0] = -0.1: out of range"),
])
def test_bad_references_are_refused_by_the_spec_in_one_line(spec, table, needle):
    with pytest.raises(SpecError) as info:
        _with(spec, **table)
    msg = str(info.value)
    assert "\n" not in msg and needle in msg, msg


def test_q_range_excursions_are_where_the_reference_leaves_the_range():
    # q2 = sin(2π·0.2 t) in the range [-0.5, 0.5]: outside while |sin| > 1/2, first at t = (π/6)/(0.4π) = 5/12 s,
    # last at 5 − 5/12, for 2/3 of the time, by up to 1/2 rad
    spec = dataclasses.replace(ARM2V, uncertainty=dataclasses.replace(ARM2V.uncertainty, q=((-0.5, 0.5),)))
    traj = Trajectory(name="s", kind="sines", tf=5.0, offset=(0.0, 0.0), amplitude=((0.3,), (1.0,)),
                      frequency=((0.2,), (0.2,)))
    (e,) = q_range_excursions(reference(traj, spec.arm), spec.uncertainty)
    step = 5.0 / 20000
    assert e["joint"] == 2 and e["range"] == [-0.5, 0.5]
    assert 5 / 12 <= e["t_first"] <= 5 / 12 + step and 5 - 5 / 12 - step <= e["t_last"] <= 5 - 5 / 12
    assert e["share"] == pytest.approx(2 / 3, abs=2e-4) and e["worst"] == pytest.approx(0.5, abs=1e-9)
    # whole turns do not count: the same swing about 2π + 0.75 stays inside [0.5, 1.0] + 2πk when small enough
    inside = dataclasses.replace(traj, offset=(0.0, 2 * math.pi + 0.75), amplitude=((0.3,), (0.2,)))
    spec2 = dataclasses.replace(spec, uncertainty=dataclasses.replace(spec.uncertainty, q=((0.5, 1.0),)))
    assert q_range_excursions(reference(inside, spec2.arm), spec2.uncertainty) == []


@settings(max_examples=200, deadline=None)
@given(q=st.floats(-30.0, 30.0), lo=st.floats(-12.0, 12.0), width=st.floats(0.01, 6.2))
def test_outside_q_ranges_is_the_distance_to_the_nearest_whole_turn_copy(q, lo, width):
    hi = lo + width
    copies = [(lo + 2 * math.pi * k, hi + 2 * math.pi * k) for k in range(-8, 9)]
    want = min(0.0 if a <= q <= b else min(abs(q - a), abs(q - b)) for a, b in copies)
    got = outside_q_ranges(np.array([[0.0, q]]), [(lo, hi)])[0, 0]
    assert got == pytest.approx(want, abs=1e-12)


def test_smooth_pieces_are_the_sign_changes_of_the_joint_rates():
    # ṙ1 ∝ −sin(2π·0.2 t): zero at 2.5 s; ṙ2 ∝ −sin(2π·0.4 t): zeros at 1.25, 2.5, 3.75 s
    ref = reference(ARM2V.trajectory[0], ARM2V.arm)
    assert np.allclose(ref.smooth_pieces([0]), [0.0, 2.5, 5.0], rtol=0, atol=1e-12)
    assert np.allclose(ref.smooth_pieces([0, 1]), [0.0, 1.25, 2.5, 2.5, 3.75, 5.0], rtol=0, atol=1e-12)
    assert np.array_equal(ref.smooth_pieces([]), [0.0, 5.0])


def test_the_paper_keeps_its_two_references_and_its_hash():
    spec = default_spec()
    assert [t.name for t in spec.trajectory] == ["circle", "figure8"]
    # the hash every certificate of the paper's design carries, from before joint-space references existed
    assert spec_sha256(spec) == "48cbb04030d46309a40bbcdbe82e63eb0059d69e1fb87ab1c9796a4f43f1a609"
    data = spec_to_dict(spec)
    assert data["trajectory"][0]["length"] is None and "orientation" not in data["trajectory"][0]


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_an_arm_without_references_gets_a_joint_space_one_inside_its_q_ranges(n):
    rng = np.random.default_rng(n)
    links = [{"length": float(rng.uniform(0.2, 1.0)), "mass": 1.0, "com": 0.1} for _ in range(n)]
    ranges = [sorted(rng.uniform(-3, 3, 2)) for _ in range(n - 1)]
    base = spec_to_dict(default_spec())
    data = {"arm": {"link": links, "gravity": 9.81}, "uncertainty": {"mass": [0.1] * n, "q": ranges},
            "controller": {**base["controller"], "lambda": [5.0] * n, "eta": [0.01] * n}}
    spec = spec_from_dict(data)
    (traj,) = spec.trajectory
    assert traj.kind == "sines" and traj.name == "joint-sines"
    ref = reference(traj, spec.arm)
    assert q_range_excursions(ref, spec.uncertainty) == []
    r = ref.evaluate(np.linspace(0.0, traj.tf, 501))["r"]
    for k, (lo, hi) in enumerate(ranges):  # the middle half of each range
        assert lo + 0.25 * (hi - lo) - 1e-12 <= r[:, k + 1].min() and r[:, k + 1].max() <= hi - 0.25 * (hi - lo) + 1e-12
    assert np.abs(ref.evaluate([0.0])["rdot"]).max() < 1e-15  # starts at rest
    assert spec_from_dict(spec_to_dict(spec)) == spec


@settings(max_examples=25, deadline=None)
@given(d=st.floats(0.05, 1.6), R=st.floats(0.05, 0.8), angle=st.floats(-3.0, 3.0), phi=st.floats(-math.pi, math.pi))
def test_three_link_circle_refused_exactly_when_the_wrist_leaves_the_annulus_or_winds(d, R, angle, phi):
    # arm3: L = (0.8, 0.6, 0.4). With the orientation φ held the wrist runs on the tip's circle shifted by
    # −L3 (cos φ, sin φ): centre at distance d from the base, radius R, so at distances |d − R| .. d + R. It must stay
    # in the open annulus 0.2 < ‖w‖ < 1.4 and not wind around the base (R < d).
    assume(min(abs(d + R - 1.4), abs(abs(d - R) - 0.2), abs(R - d)) > 1e-3)
    wc = np.array([d * math.cos(angle), d * math.sin(angle)])
    c = wc + 0.4 * np.array([math.cos(phi), math.sin(phi)])
    traj = Trajectory(name="c", kind="circle", center=(float(c[0]), float(c[1])), radius=R, tf=5.0,
                      start=(float(c[0] + R), float(c[1])), orientation=phi)
    bad = d + R > 1.4 or abs(d - R) < 0.2 or R > d
    if bad:
        with pytest.raises(SimError, match="trajectory 'c'"):
            reference(traj, ARM3.arm)
    else:
        r = reference(traj, ARM3.arm).evaluate(np.linspace(0, 5, 1001))["r"]
        assert np.abs(np.diff(r, axis=0)).max() < math.pi and np.abs(r.sum(axis=1) - phi).max() < 1e-12
