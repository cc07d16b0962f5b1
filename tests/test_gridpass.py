"""The run's grid outputs read in place (sim/closedloop.py) and the host's compiler flags (sim/compiled.py)."""

from __future__ import annotations

import platform
import re
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from sim import compiled
from sim.campaign.runs import build_loop, context
from sim.cases import point_at
from sim.closedloop import ClosedLoop
from tests.test_campaign_nlink import _short
from verify.spec import parse_spec, spec_to_dict

ROOT = Path(__file__).resolve().parent.parent


def _cpu_has_avx() -> bool:
    """The kernel's word for it (/proc/cpuinfo), not the compiler's: an independent source."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    found = re.search(r"(?m)^flags\s*:(.*)$", text)
    return platform.machine() in ("x86_64", "AMD64") and found is not None and "avx" in found.group(1).split()


def test_the_host_flag_is_there_exactly_when_the_cpu_has_avx():
    """-mavx joins the flags where the CPU has AVX; the flags are the key's, so a library built with it is never
    the answer to a key computed without it (a machine without AVX sharing the cache)."""
    assert compiled.FLAGS[:len(compiled.BASE_FLAGS)] == compiled.BASE_FLAGS
    assert ("-mavx" in compiled.FLAGS) == _cpu_has_avx()
    assert compiled.jit_options()["jit_options"]["flags"] == list(compiled.FLAGS)


def test_the_key_changes_with_the_host_flags(monkeypatch):
    x = ca.SX.sym("x")
    fun = ca.Function("f", [x], [ca.sin(x)])
    keys = set()
    for host in ((), ("-mavx",)):
        monkeypatch.setattr(compiled, "_host_flags", lambda host=host: host)
        assert compiled.FLAGS == compiled.BASE_FLAGS + host
        keys.add(compiled.cache_key(fun))
    assert len(keys) == 2


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    """The 3-link example for 0.2 s with a sine disturbance and measurement noise: virtual machine and compiled
    (a cache of its own)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("SMC_VERIFY_CACHE", str(tmp_path_factory.mktemp("cache")))
    text = _short(ROOT / "examples/nlink/arm3.toml", 0.2) + """
[simulation]
disturbance = "sine"
disturbance_amplitude = [0.3, 0.2, 0.1]
noise_q = [1e-3, 2e-3, 1e-3]
noise_qdot = [1e-2, 0.0, 2e-2]
"""
    spec = parse_spec(text)
    vm = build_loop(context(spec_to_dict(spec), None, "componentwise", spec.trajectory[0].name, compile=False))[1]
    loop = ClosedLoop(spec, vm.model, vm.ref, vm.law, compile=True)
    yield spec, vm, loop
    mp.undo()


def _outputs_point_by_point(loop: ClosedLoop, run, p: np.ndarray) -> dict[str, np.ndarray]:
    """e, s, ṡ, u, K, the end effector at every grid point from the loop's (unmapped) outputs function in the
    virtual machine, one call per point, and d(t) from the disturbance's own evaluation."""
    n, N = loop.n, loop.tgrid.size
    th, nd = loop._ntheta, loop.disturbance.n_params
    d = loop.disturbance.evaluate(loop.tgrid, p[th:th + nd])
    noise = p[th + nd:].reshape(N, 2 * n) if loop.noisy else np.zeros((N, 2 * n))
    X = np.hstack([run.arrays["q"], run.arrays["qdot"]])
    refs = loop._reference
    Y = np.array([np.asarray(loop.outputs(X[k], p[:th], refs["r"][k], refs["rdot"][k], refs["rddot"][k], d[k],
                                          noise[k])).ravel() for k in range(N)])
    out, at = {}, 0
    for k in loop._output_names:
        out[k] = Y[:, at:at + n]
        at += n
    out["ee"], out["d"] = Y[:, at:], d
    return out


def test_the_grid_outputs_are_the_outputs_function_at_every_point(noisy):
    """Both grid passes (a compiled C loop reading the integrator's buffer in place; NumPy rows) give, to the last
    bit, what the outputs function gives point by point on the run's states, with the noise and d(t)."""
    spec, vm, loop = noisy
    assert loop.builds["grid"].how == "compiled" and vm.builds["grid"].how == "vm" and loop.noisy
    pt = point_at(spec, "x", [0.1, -0.1, 0.05, 0.1, 0.0, -0.1, 0.2, 0.0, 0.0, 0.0])
    kw = {"amplitude": [0.5, 0.2, -0.3], "offset": [0.01, 0.0, -0.01]}
    for each in (loop, vm):
        run = each.simulate(pt, **kw)
        want = _outputs_point_by_point(each, run, each.parameters(pt, amplitude=kw["amplitude"]))
        for k, a in want.items():
            assert np.array_equal(run.arrays[k], a), k
            assert run.arrays[k].flags.c_contiguous and run.arrays[k].shape == a.shape
        assert np.abs(run.arrays["d"]).max() > 0.1 and np.abs(run.arrays["u"]).max() > 0


def test_a_run_keeps_its_arrays_when_the_loop_runs_again(noisy):
    """The arrays of a run are its own: the next run (another point) overwrites the pass's buffer, not them."""
    spec, _, loop = noisy
    first = loop.simulate(point_at(spec, "a", [0.1] * 10))
    kept = {k: a.copy() for k, a in first.arrays.items()}
    second = loop.simulate(point_at(spec, "b", [-0.1] * 10), offset=[0.02, -0.02, 0.0])
    assert all(np.array_equal(first.arrays[k], kept[k]) for k in kept)
    assert not np.array_equal(first.arrays["sdot"], second.arrays["sdot"])
    assert not np.shares_memory(first.arrays["u"], second.arrays["u"])
