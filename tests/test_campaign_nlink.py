"""Campaigns on n-joint arms: every uncertain parameter is a dimension, a row is the sim's own run at its point,
and the campaign runs on every shipped example with the three methods."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from sim.campaign import Campaign, run_campaign
from sim.campaign.engine import LocalEngine
from sim.campaign.runs import _offsets, build_loop, context, dimensions, montecarlo_point, run_batch
from sim.cases import point_at
from sim.metrics import parameters_in_box, run_metrics
from verify.spec import load_spec, parse_spec, spec_to_dict

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted(ROOT.glob("examples/**/*.toml"))


def _short(path: Path, tf: float = 0.2) -> str:
    """The example with every trajectory shortened to ``tf`` (the campaign machinery under test, not the physics)."""
    return re.sub(r"(?m)^tf\s*=\s*[0-9.eE+-]+", f"tf = {tf}", path.read_text(encoding="utf-8"))


def test_every_uncertain_parameter_is_a_dimension():
    spec = load_spec(str(ROOT / "examples/nlink/arm3.toml"))
    names = [d.name for d in dimensions(spec)]
    assert names[:3] == ["mass_scale_1", "mass_scale_2", "mass_scale_3"]
    assert {"inertia_scale_1", "inertia_scale_2", "inertia_scale_3", "payload_scale"} <= set(names)
    spec2 = load_spec(str(ROOT / "examples/nlink/arm2_vertical.toml"))
    assert {"friction_scale_1", "friction_scale_2"} <= {d.name for d in dimensions(spec2)}
    for d in dimensions(spec):
        assert d.lo == -d.hi and d.hi > 0


def test_a_row_is_the_sims_run_at_its_point(tmp_path):
    """Run 3 of a campaign on the 3-link arm against ClosedLoop.simulate at the same sim.cases point."""
    path = ROOT / "examples/nlink/arm3.toml"
    spec = parse_spec(_short(path))
    ctx = context(spec_to_dict(spec), None, "componentwise", spec.trajectory[0].name)
    dims = dimensions(spec)
    point = montecarlo_point(spec, dims, 7, 3)
    row = run_batch(ctx, [3], [point])[0]
    assert row["error"] == ""
    _, loop = build_loop(ctx)
    pt = point_at(spec, "x", _offsets(spec, point))
    ref = loop.simulate(pt)
    m = run_metrics(spec, ref, pt)
    assert row["INE"] == pytest.approx(m["INE"], rel=1e-9) and row["INU"] == pytest.approx(m["INU"], rel=1e-9)
    assert [row[f"peak_u_{i}"] for i in (1, 2, 3)] == pytest.approx(m["peak_torque"], rel=1e-9)
    assert row["mass_2"] == pytest.approx(spec.arm.masses[1] * (1 + point["mass_scale_2"]))
    assert row["in_certified_box"] == (parameters_in_box(spec, pt) and all(m["q_in_box"]))


@pytest.mark.slow
@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
@pytest.mark.parametrize("method", ["montecarlo", "vertices", "falsify"])
def test_every_example_with_every_method(path, method, tmp_path):
    spec = parse_spec(_short(path))
    dims = dimensions(spec)
    runs = {"montecarlo": 4, "vertices": None, "falsify": 6}[method]
    c = Campaign(spec, None, tmp_path / "c", method, runs, "INE", 0, "componentwise", None, None)
    c.check()
    s = run_campaign(c, LocalEngine())
    rows = pq.read_table(tmp_path / "c" / "runs.parquet").to_pylist()
    assert s["runs"] == len(rows) == (2 ** len(dims) if method == "vertices" else runs)
    assert s["failed"] == 0 and np.isfinite(s["worst"]["value"])
