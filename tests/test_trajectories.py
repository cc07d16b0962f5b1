"""References: AD derivatives through eq (2) against independent kinematics; refusal of unusable paths."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from sim import SimError, reference
from sim.crosscheck import joint_reference, path_derivatives
from verify.model import forward_kinematics
from verify.spec import Trajectory, default_spec

SPEC = default_spec()
TT = np.linspace(0.0, 5.0, 201)


@pytest.mark.parametrize("traj", SPEC.trajectory, ids=lambda t: t.name)
def test_reference_matches_differential_kinematics(traj):
    ref = reference(traj, SPEC.arm)
    got = ref.evaluate(TT)
    r, rd, rdd = joint_reference(traj, SPEC.arm.lengths, TT)
    assert np.abs(got["r"] - r).max() < 1e-12
    assert np.abs(got["rdot"] - rd).max() < 1e-10
    assert np.abs(got["rddot"] - rdd).max() < 1e-9
    p, _, _ = path_derivatives(traj, TT)
    x, y = forward_kinematics(SPEC.arm.lengths, got["r"].T)
    assert np.abs(np.column_stack([x, y]) - p).max() < 1e-12
    assert np.all((got["r"][:, 1] > 0) & (got["r"][:, 1] < math.pi))  # the positive elbow branch


@pytest.mark.parametrize("traj", SPEC.trajectory, ids=lambda t: t.name)
def test_ad_derivatives_agree_with_finite_differences(traj):
    ref = reference(traj, SPEC.arm)
    h = 1e-5
    t = np.linspace(0.1, 4.9, 50)
    plus, minus, mid = ref.evaluate(t + h), ref.evaluate(t - h), ref.evaluate(t)
    assert np.abs((plus["r"] - minus["r"]) / (2 * h) - mid["rdot"]).max() < 1e-7
    assert np.abs((plus["rdot"] - minus["rdot"]) / (2 * h) - mid["rddot"]).max() < 1e-6


def test_reference_starts_at_rest_and_start_point_is_its_ik():
    traj = SPEC.trajectory[0]
    ref = reference(traj, SPEC.arm)
    x, y = forward_kinematics(SPEC.arm.lengths, ref.q0)
    assert abs(x - traj.start[0]) < 1e-12 and abs(y - traj.start[1]) < 1e-12
    assert np.abs(ref.evaluate([0.0])["rdot"]).max() == 0.0


def _circle(center, radius, **kw):
    start = (center[0] + radius, center[1])
    return Trajectory(name="c", kind="circle", center=center, radius=radius, tf=5.0, start=start, **kw)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(d=st.floats(0.3, 1.8), R=st.floats(0.05, 1.0), angle=st.floats(-math.pi, math.pi))
def test_circle_refused_exactly_when_it_leaves_the_workspace_or_winds_around_the_base(d, R, angle):
    # L1 = L2 = 1: the workspace is the open disc of radius 2 minus the base; the points of the circle are at
    # distances |d - R| .. d + R from the base, and it winds around the base when R > d.
    assume(abs(d + R - 2) > 1e-3 and abs(R - d) > 1e-3)
    # A winding circle is refused because r1 would jump by 2π inside (0, tf). With the centre exactly on the
    # negative x-axis the start lies on atan2's branch cut in the centre-turned frame, the jump falls on t = 0
    # and t = tf, and r1 is continuous (it gains 2π): accepted, rightly. Keep away from that measure-zero case.
    assume(abs(abs(angle) - math.pi) > 1e-6)
    traj = _circle((d * math.cos(angle), d * math.sin(angle)), R)
    bad = d + R > 2 or R > d
    if bad:
        with pytest.raises(SimError, match="trajectory 'c'"):
            reference(traj, SPEC.arm)
    else:
        ref = reference(traj, SPEC.arm)
        r = ref.evaluate(np.linspace(0, 5, 1001))["r"]
        # no 2π jump: a wrap shows as a step of about 2π; a circle that passes within millimetres of the base
        # legitimately sweeps r1 by more than 1 rad per 5 ms sample (1.24 rad at d - R = 0.004 m), never by π
        assert np.abs(np.diff(r, axis=0)).max() < math.pi


@pytest.mark.parametrize("traj, match", [
    (_circle((1.0, 1.0), 1.2), "unreachable"),
    (dataclasses.replace(_circle((0.5, 0.0), 0.5), start=(1.0, 0.2)), "elbow singularity"),
    (dataclasses.replace(_circle((1.0, 0.0), 1.0), start=(1.0, 0.5)), "elbow singularity"),
    (dataclasses.replace(_circle((1.0, 1.0), 0.5), start=(2.5, 0.0)), "unreachable"),
    (Trajectory(name="c", kind="figure8", center=(1.0, 1.0), length=1.5, width=0.25, tf=5.0,
                start=(1.3, 1.0)), "leaves the workspace"),
])
def test_bad_references_are_refused_with_one_line(traj, match):
    with pytest.raises(SimError, match=match) as info:
        reference(traj, SPEC.arm)
    assert "\n" not in str(info.value)
