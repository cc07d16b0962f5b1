"""The campaign's lean run evaluation (sim/campaign/fast.py) against the closed loop's full run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.campaign.fast import FastLoop, jit_options
from sim.campaign.runs import build_loop, context
from sim.cases import point_at
from sim.closedloop import ClosedLoop
from sim.errors import SimError
from sim.metrics import run_metrics
from tests.test_campaign import SHORT
from verify.spec import parse_spec, spec_to_dict

# every input the lean path handles: masses, a random disturbance, measurement noise, an initial offset
NOISY = SHORT + "noise_q = [0.001, 0.002]\nnoise_qdot = [0.01, 0.0]\n"


@pytest.fixture(scope="module")
def loop():
    spec = parse_spec(NOISY)
    _, base = build_loop(context(spec_to_dict(spec), None, "componentwise", "circle"))
    # a 0.1 s horizon: the noise parameters (4 per grid point) make a run's right-hand side costly
    return spec, ClosedLoop(spec, base.model, base.ref, base.law, horizon=0.1)


@pytest.mark.parametrize("compile", [False] + ([True] if jit_options() else []))
def test_lean_run_is_the_full_run(loop, compile, tmp_path, monkeypatch):
    """Same integration on the same grid: every array the metrics read and every metric agree with
    ClosedLoop.simulate (the uncompiled reference path) to rounding. Compiling leaves no file behind."""
    spec, full_loop = loop
    monkeypatch.chdir(tmp_path)
    fast = FastLoop(full_loop, compile=compile)
    assert fast.compiled == compile and list(tmp_path.iterdir()) == [] and Path.cwd() == tmp_path
    rng = np.random.default_rng(1)
    for _ in range(2):
        kw = {"amplitude": rng.uniform(-1, 1, 2) * [2.0, 0.5], "disturbance_seed": int(rng.integers(1000)),
              "noise": rng.standard_normal((full_loop.tgrid.size, 4)) * [0.001, 0.002, 0.01, 0.0],
              "offset": [rng.uniform(-0.02, 0.02), 0.0]}
        masses = np.asarray(spec.arm.masses) * (1 + rng.uniform(-0.27, 0.27, 2))
        a, b = full_loop.simulate(masses, **kw), fast.simulate(masses, **kw)
        assert set(b.arrays) == {"t", "q", "qdot", "s", "sdot", "u"}
        for k in b.arrays:
            np.testing.assert_allclose(b.arrays[k], a.arrays[k], rtol=1e-12, atol=1e-12, err_msg=k)
        assert b.INE == pytest.approx(a.INE, rel=1e-12) and b.INU == pytest.approx(a.INU, rel=1e-12)
        assert b.stats["nsteps"] == a.stats["nsteps"] > 0
        ma, mb = run_metrics(spec, a, 0.1), run_metrics(spec, b, 0.1)
        for k in ("INE", "INU", "peak_torque", "total_variation", "chattering", "reachability_margin",
                  "reach_time", "reachability_violations", "q2_in_box"):
            assert mb[k] == pytest.approx(ma[k], rel=1e-9, abs=1e-12), k


@pytest.mark.slow
def test_lean_run_is_the_full_run_on_a_three_link_arm():
    """The same on the 3-link example (gravity, payload, inertias; 0.1 s): the layout of the loop's parameters
    (π, φ, disturbance) and outputs (n rows each) is read off the loop, not assumed."""
    from tests.test_campaign_nlink import ROOT, _short

    spec = parse_spec(_short(ROOT / "examples/nlink/arm3.toml", 0.1))
    _, loop = build_loop(context(spec_to_dict(spec), None, "componentwise", spec.trajectory[0].name))
    fast = FastLoop(loop)
    pt = point_at(spec, "x", [0.1, -0.1, 0.05, 0.1, 0.0, -0.1, 0.2, 0.0, 0.0, 0.0])
    a, b = loop.simulate(pt, offset=[0.01, 0.0, -0.01]), fast.simulate(pt, offset=[0.01, 0.0, -0.01])
    assert b.arrays["u"].shape == (loop.tgrid.size, 3)
    for k in b.arrays:
        np.testing.assert_allclose(b.arrays[k], a.arrays[k], rtol=1e-12, atol=1e-12, err_msg=k)
    assert b.INE == pytest.approx(a.INE, rel=1e-12) and b.point is not None and np.all(b.point.pi == pt.pi)
def test_a_large_campaign_compiles_and_its_rows_are_the_same(tmp_path, monkeypatch):
    """Campaigns of >= COMPILE_FROM runs evaluate compiled (given a C compiler); the rows do not depend on it."""
    import sim.campaign as campaign
    from sim.campaign.engine import LocalEngine
    from sim.campaign.runs import _FAST
    from tests.test_campaign import _campaign, _rows

    spec = parse_spec(SHORT)
    key = context(spec_to_dict(spec), None, "componentwise", "circle")["key"]
    rows = {}
    for threshold in (1000, 4):  # first in the virtual machine, then compiled
        monkeypatch.setattr(campaign, "COMPILE_FROM", threshold)
        campaign.run_campaign(_campaign(spec, tmp_path / str(threshold), runs=4), LocalEngine())
        assert _FAST[(key, threshold == 4)].compiled == (threshold == 4 and jit_options() is not None)
        rows[threshold] = _rows(tmp_path / str(threshold))
    for a, b in zip(rows[1000], rows[4], strict=True):
        assert a.keys() == b.keys()
        for k in a:
            assert a[k] == b[k] or (isinstance(a[k], float) and a[k] == pytest.approx(b[k], rel=1e-12)), k


def test_a_failed_lean_run_is_named_like_a_full_run(loop):
    """The lean run's integrator fails within its step budget: the message is the loop's (time, CVODES flag)."""
    spec, full_loop = loop
    tight = ClosedLoop(spec, full_loop.model, full_loop.ref, full_loop.law, horizon=0.1, max_num_steps=5)
    with pytest.raises(SimError, match=r"integrator failed for componentwise-circle .* at t = .*CV_TOO_MUCH_WORK"):
        FastLoop(tight, compile=False).simulate(spec.arm.masses)
