"""Robustness campaigns (sim/campaign): points, determinism, resume, Dask, a killed worker, falsification, claims."""

from __future__ import annotations

import itertools
import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from sim.campaign import Campaign, run_campaign
from sim.campaign.__main__ import main
from sim.campaign.engine import DaskEngine, LocalEngine
from sim.campaign.runs import context, dimensions, montecarlo_point, run_batch, unit_point, vertex_point
from verify.spec import DEFAULT_TOML, parse_spec, spec_to_dict

ROOT = Path(__file__).resolve().parents[1]

# the paper's arm and box on a short circle (0.5 s): the campaign machinery, not the physics, is under test
SHORT = DEFAULT_TOML.split("[[trajectory]]")[0] + """
[[trajectory]]
name = "circle"
kind = "circle"
center = [1.0, 1.0]
radius = 0.5
tf = 0.5
start = [1.3, 1.2]

[simulation]
disturbance = "random"
disturbance_amplitude = [2.0, 0.5]
initial_offset = [0.02, 0.0]
"""


@pytest.fixture(scope="module")
def short_spec(tmp_path_factory):
    path = tmp_path_factory.mktemp("spec") / "short.toml"
    path.write_text(SHORT, encoding="utf-8")
    return path, parse_spec(SHORT)


def _rows(folder, drop=("seconds",)):
    rows = pq.read_table(Path(folder) / "runs.parquet").to_pylist()
    return [{k: v for k, v in r.items() if k not in drop} for r in rows]


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.keys() == y.keys()
        for k in x:
            assert x[k] == y[k] or (isinstance(x[k], float) and np.isnan(x[k]) and np.isnan(y[k])), (k, x[k], y[k])


def test_points_depend_only_on_seed_and_index_and_fill_the_box(short_spec):
    _, spec = short_spec
    dims = dimensions(spec)
    assert [d.name for d in dims] == ["mass_scale_1", "mass_scale_2", "disturbance_1", "disturbance_2", "offset_1"]
    pts = [montecarlo_point(spec, dims, 5, i) for i in range(400)]
    assert pts[17] == montecarlo_point(spec, dims, 5, 17)
    assert pts[17] != montecarlo_point(spec, dims, 6, 17) and pts[17] != pts[18]
    for d in dims:
        v = np.array([p[d.name] for p in pts])
        assert v.min() >= d.lo and v.max() <= d.hi
        # uniform: each half of the range holds about half of the points
        assert 0.4 < np.mean(v < 0.5 * (d.lo + d.hi)) < 0.6
    assert all(p["offset_2"] == 0.0 and p["noise_level"] == 0.0 for p in pts)
    corners = {tuple(vertex_point(spec, dims, i)[d.name] for d in dims) for i in range(2 ** len(dims))}
    assert corners == set(itertools.product(*[(d.lo, d.hi) for d in dims]))


@pytest.mark.parametrize("extra, field", [
    (["--runs", "0"], "--runs 0"),
    (["--controller", "pid"], "--controller 'pid'"),
    (["--trajectory", "square"], "--trajectory 'square'"),
    (["--method", "vertices", "--runs", "3"], "--runs 3"),
    (["--objective", "cost"], "--objective"),
    (["--workers", "-1"], "--workers -1"),
    (["--seed", "-2"], "--seed -2"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(short_spec, tmp_path, capsys, extra, field):
    path, _ = short_spec
    out = tmp_path / "out"
    argv = [str(path), "--out", str(out), "--controller", "componentwise", "--workers", "0", *extra]
    if extra[0] == "--objective":  # refused by argparse itself
        with pytest.raises(SystemExit) as exc:
            main(argv)
        code = exc.value.code
    else:
        code = main(argv)
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and field in err and "\n" not in err
    assert not out.exists()


def _campaign(spec, out, **kw):
    opts = {"method": "montecarlo", "runs": 12, "controller": "componentwise", "seed": 3, "batch": 3, **kw}
    c = Campaign(spec, None, Path(out), **opts)
    c.check()
    return c


def test_determinism_and_consistency_with_a_direct_run(short_spec, tmp_path):
    _, spec = short_spec
    a = run_campaign(_campaign(spec, tmp_path / "a"), LocalEngine())
    b = run_campaign(_campaign(spec, tmp_path / "b", batch=5), LocalEngine())
    _same(_rows(tmp_path / "a"), _rows(tmp_path / "b"))
    assert a["worst"] == b["worst"] and a["reused"] == 0
    rows = _rows(tmp_path / "a")
    assert [r["run"] for r in rows] == list(range(12))
    # a row is the run of its parameters: simulate run 7 again on its own
    c = _campaign(spec, tmp_path / "a")
    ctx = context(spec_to_dict(spec), None, "componentwise", "circle")
    again = run_batch(ctx, [7], [montecarlo_point(spec, c.dims, 3, 7)])[0]
    assert again["INE"] == rows[7]["INE"] and again["chattering"] == rows[7]["chattering"]
    # the worst run's trajectory is kept and re-simulates to the same INE
    w = a["worst"]
    assert w["value"] == max(r["INE"] for r in rows) and w["resimulated_INE"] == w["value"]
    npz = np.load(tmp_path / "a" / "worst.npz")
    assert np.all(np.abs(npz["d"]) <= np.abs([w["parameters"]["disturbance_1"], w["parameters"]["disturbance_2"]])
                  + 1e-12)
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["runs"] == 12 and summary["method"] == "montecarlo" and summary["engine"]["kind"] == "in-process"
    # a disturbance outside uncertainty.disturbance (absent: bound 0) leaves the certified claims
    assert not any(r["in_certified_box"] for r in rows if r["disturbance_1"] != 0.0)


class _Interrupted(LocalEngine):
    """Stops (like Ctrl-C) after ``after`` batches."""

    def __init__(self, after):
        self.after = after

    def map(self, ctx, batches):
        for k, rows in enumerate(super().map(ctx, batches)):
            if k == self.after:
                raise KeyboardInterrupt
            yield rows


def test_interrupted_campaign_resumes_and_reuses_its_runs(short_spec, tmp_path):
    _, spec = short_spec
    run_campaign(_campaign(spec, tmp_path / "full"), LocalEngine())
    with pytest.raises(KeyboardInterrupt):
        run_campaign(_campaign(spec, tmp_path / "cut"), _Interrupted(after=2))
    assert not (tmp_path / "cut" / "runs.parquet").exists()
    assert len(list((tmp_path / "cut" / "parts").glob("part-*.parquet"))) == 2
    resumed = run_campaign(_campaign(spec, tmp_path / "cut"), LocalEngine())
    assert resumed["reused"] == 6 and resumed["simulated"] == 6
    _same(_rows(tmp_path / "cut", drop=("seconds",)), _rows(tmp_path / "full"))
    # asking for more runs later reuses all twelve
    more = run_campaign(_campaign(spec, tmp_path / "cut", runs=15), LocalEngine())
    assert more["reused"] == 12 and more["simulated"] == 3 and more["runs"] == 15
    # another campaign in the same folder is refused before anything is written
    from sim.errors import SimError

    with pytest.raises(SimError, match="another campaign"):
        run_campaign(_campaign(spec, tmp_path / "cut", seed=4), LocalEngine())


def test_falsify_finds_worse_than_nominal_and_replays(short_spec, tmp_path):
    _, spec = short_spec
    c = _campaign(spec, tmp_path / "f", method="falsify", runs=24, objective="INE", batch=None)
    s = run_campaign(c, LocalEngine())
    ctx = context(spec_to_dict(spec), None, "componentwise", "circle")
    nominal = run_batch(ctx, [0], [unit_point(spec, c.dims, np.full(len(c.dims), 0.5))])[0]["INE"]
    assert s["worst"]["value"] > nominal
    curve = [v for _, v in s["progress"]]
    assert curve == sorted(curve) and curve[-1] == s["worst"]["value"]
    again = run_campaign(_campaign(spec, tmp_path / "f", method="falsify", runs=24, objective="INE", batch=None),
                         LocalEngine())
    assert again["reused"] == 24 and again["worst"] == s["worst"]


# --- Dask: a real scheduler and workers as separate processes ------------------------------------------------

def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster():
    """`dask scheduler` and `dask worker --nworkers 2 --nthreads 1` on loopback, as the README shows."""
    port = _free_port()
    dask = str(Path(sys.executable).parent / "dask")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    address = f"tcp://127.0.0.1:{port}"
    procs.append(subprocess.Popen([dask, "worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard",
                                   "--host", "127.0.0.1"], env=env, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL))
    from distributed import Client

    with Client(address, timeout=60) as client:
        client.wait_for_workers(2, timeout=120)
    yield address
    for p in reversed(procs):
        p.send_signal(signal.SIGINT)
    for p in reversed(procs):
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()


@pytest.mark.slow
def test_campaign_through_a_scheduler_and_two_workers(short_spec, cluster, tmp_path, capsys):
    path, spec = short_spec
    out = tmp_path / "dask"
    code = main([str(path), "--out", str(out), "--controller", "componentwise", "--runs", "12", "--seed", "3",
                 "--batch", "3", "--scheduler", cluster, "--quiet"])
    assert code == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["engine"] == {"kind": "scheduler", "scheduler": cluster, "workers": 2}
    run_campaign(_campaign(spec, tmp_path / "local"), LocalEngine())
    drop = ("seconds",)
    _same(_rows(out, drop), _rows(tmp_path / "local", drop))


@pytest.mark.slow
def test_a_killed_worker_loses_no_run(short_spec, cluster, tmp_path):
    _, spec = short_spec
    from distributed import Client

    with Client(cluster, timeout=30) as client:
        pids = client.run(os.getpid)
    killed = []

    def kill_one(rows, done):
        if not killed and done >= 2:
            pid = next(iter(pids.values()))
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    c = _campaign(spec, tmp_path / "k", runs=30, batch=2)
    with DaskEngine(address=cluster) as engine:
        summary = run_campaign(c, engine, kill_one)
    assert killed
    rows = _rows(tmp_path / "k")
    assert [r["run"] for r in rows] == list(range(30)) and summary["runs"] == 30
    run_campaign(_campaign(spec, tmp_path / "ref", runs=30), LocalEngine())
    _same(rows, _rows(tmp_path / "ref"))
    # the nanny restarts the killed worker; wait so that the module's other tests see two again
    with Client(cluster, timeout=30) as client:
        client.wait_for_workers(2, timeout=120)
        assert killed[0] not in client.run(os.getpid).values()


@pytest.mark.slow
def test_reachability_of_proposed_in_the_certified_box_on_an_embedded_cluster(tmp_path, capsys):
    """The certificate (verify.certify, product gains) claims s_i ṡ_i + η_i |s_i| ≤ 0 outside the layer."""
    spec_text = DEFAULT_TOML.replace("tf = 5.0", "tf = 2.0")  # proposed: the verdict's (product) gains
    path = tmp_path / "product.toml"
    path.write_text(spec_text, encoding="utf-8")
    out = tmp_path / "reach"
    code = main([str(path), "--out", str(out), "--runs", "16", "--objective", "reachability", "--workers", "2",
                 "--quiet"])
    assert code == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["violations"]["claimed"] is True and summary["violations"]["count"] == 0
    assert summary["engine"]["kind"] == "local-cluster" and summary["engine"]["workers"] == 2
    rows = _rows(out)
    assert all(r["in_certified_box"] for r in rows)
    assert max(r["reachability"] for r in rows) <= 0.0
    assert summary["certificate_verdict"] == "certified" and (out / "certificate.json").exists()
    # the same campaign again reuses every run and the kept certificate
    code = main([str(path), "--out", str(out), "--runs", "16", "--objective", "reachability", "--workers", "0",
                 "--quiet"])
    assert code == 0 and json.loads((out / "summary.json").read_text())["reused"] == 16


def test_a_planted_counterexample_is_reported_loudly(short_spec, tmp_path, capsys):
    """Gains at 1 % of the certified ones break reachability: the campaign must say so.

    The planted certificate is handed over in-process (a forged file is refused by ``--cert`` through
    verify.check, as it must be: see the second half)."""
    from tests.sim_fixture import gains_certificate

    _, spec = short_spec
    text = SHORT.replace('disturbance = "random"', 'disturbance = "none"').replace(
        "tanh_slope = 1000.0", 'tanh_slope = 1000.0\nformulation = "product"')
    spec = parse_spec(text)
    cert = {**gains_certificate(spec, inverse_scale=0.01, formulation="product"), "verdict": "certified"}
    c = _campaign(spec, tmp_path / "bad", runs=4, objective="reachability", controller="proposed")
    c.certificate = cert
    s = run_campaign(c, LocalEngine())
    assert s["violations"]["claimed"] and s["violations"]["count"] == 4
    assert s["violations"]["runs"][0]["reachability"] > 0
    # the same forged certificate as a file: refused with one line, nothing run
    path = tmp_path / "planted.toml"
    path.write_text(text, encoding="utf-8")
    (tmp_path / "cert.json").write_text(json.dumps(cert), encoding="utf-8")
    code = main([str(path), "--out", str(tmp_path / "refused"), "--runs", "4", "--objective", "reachability",
                 "--workers", "0", "--cert", str(tmp_path / "cert.json"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "refused by verify.check" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "refused" / "summary.json").exists()


def test_report_section_reads_the_campaign(short_spec, tmp_path):
    from reports.campaign import campaign_figures, campaign_section, load_campaign
    from reports.data import ReportInputError
    from reports.fmt import num

    _, spec = short_spec
    s = run_campaign(_campaign(spec, tmp_path / "r"), LocalEngine())
    data = load_campaign(tmp_path / "r")
    rows = _rows(tmp_path / "r")
    assert np.array_equal(data["INE"], [r["INE"] for r in rows])
    section = campaign_section(data, None)
    text = json.dumps(section, ensure_ascii=False)
    stats = next(b for b in section["blocks"] if b.get("id") == "tab-campaign-stats")
    assert stats["rows"][0][4] == num(max(r["INE"] for r in rows)) and stats["rows"][1][1] == num(
        min(r["INU"] for r in rows))
    assert f"run {s['worst']['run']}" in text and "no run can contradict" in text
    figs = campaign_figures(data)
    assert set(figs) == {"campaign-dist", "campaign-progress"} and all("<svg" in v for v in figs.values())
    (tmp_path / "r" / "summary.json").write_text("{}")
    with pytest.raises(ReportInputError, match="summary.json lacks runs"):
        load_campaign(tmp_path / "r")
