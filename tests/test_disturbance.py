"""Disturbance, measurement noise and the chattering metrics (sim/disturbance.py, sim/metrics.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim.closedloop import ClosedLoop
from sim.controllers import control_law
from sim.disturbance import TONES, Disturbance, noise_samples
from sim.metrics import high_frequency_share, reachability, reachability_margin, total_variation
from sim.trajectories import reference
from verify.model import ArmModel
from verify.spec import DEFAULT_TOML, SpecError, default_spec, parse_spec


def _spec(**simulation):
    spec = default_spec()
    return dataclasses.replace(spec, simulation=dataclasses.replace(spec.simulation, **simulation))


def _loop(spec, horizon=0.5, controller="componentwise"):
    model = ArmModel(spec.arm)
    ref = reference(spec.trajectory[0], spec.arm)
    return ClosedLoop(spec, model, ref, control_law(controller, spec, model, ref, None), horizon=horizon)


@pytest.mark.parametrize("text, field", [
    ('disturbance = "gust"', "simulation.disturbance"),
    ("disturbance_amplitude = [1.0, -1.0]", "simulation.disturbance_amplitude"),
    ("noise_qdot = [-1e-3, 0.0]", "simulation.noise_qdot"),
    ("disturbance_frequency = 0.0", "simulation.disturbance_frequency"),
    ("chattering_cutoff = 500.0", "simulation.chattering_cutoff"),
    ("noise_seed = 1.5", "simulation.noise_seed"),
    ("initial_offset = [0.1]", "simulation.initial_offset"),
])
def test_bad_simulation_fields_name_field_and_value(text, field):
    with pytest.raises(SpecError) as err:
        parse_spec(DEFAULT_TOML + text + "\n")
    message = str(err.value)
    assert message.startswith(field) and "\n" not in message


def test_random_disturbance_is_seeded_bounded_and_the_multisine():
    spec = _spec(disturbance="random", disturbance_amplitude=(3.0, 0.5), disturbance_frequency=2.0,
                 disturbance_seed=7)
    dist = Disturbance.from_spec(spec.simulation)
    t = np.linspace(0.0, 5.0, 20001)
    p = dist.params()
    d = dist.evaluate(t, p)
    assert np.array_equal(d, dist.evaluate(t, dist.params(seed=7)))
    assert not np.allclose(d, dist.evaluate(t, dist.params(seed=8)))
    assert np.all(np.abs(d) <= np.array([3.0, 0.5]) + 1e-12)
    # independent numpy formula of the documented multisine
    phi = np.random.default_rng(7).uniform(0.0, 2 * np.pi, size=(2, TONES))
    f = 2.0 * np.arange(1, TONES + 1) / TONES
    expect = np.stack([np.sin(2 * np.pi * f[None, :] * t[:, None] + phi[i][None, :]).sum(1) for i in range(2)], 1)
    assert np.allclose(d, expect * np.array([3.0, 0.5]) / TONES, atol=1e-12)


@pytest.mark.parametrize("kind, expect", [
    ("constant", lambda t: np.ones_like(t)),
    ("step", lambda t: (t >= 0.25).astype(float)),
    ("sine", lambda t: np.sin(2 * np.pi * 3.0 * t)),
])
def test_deterministic_disturbances(kind, expect):
    spec = _spec(disturbance=kind, disturbance_amplitude=(2.0, 1.0), disturbance_frequency=3.0,
                 disturbance_start=0.25)
    dist = Disturbance.from_spec(spec.simulation)
    t = np.linspace(0.0, 1.0, 1001)
    assert np.allclose(dist.evaluate(t, dist.params()), expect(t)[:, None] * np.array([2.0, 1.0]), atol=1e-12)


def test_disturbance_enters_the_plant_consistently():
    """ṡ reported on the grid (with d) matches the time derivative of s; a constant d changes the run."""
    loop = _loop(_spec(disturbance="constant", disturbance_amplitude=(20.0, 5.0)))
    run = loop.simulate(loop.spec.arm.masses)
    base = _loop(default_spec()).simulate(loop.spec.arm.masses)
    a = run.arrays
    assert np.allclose(a["d"], [20.0, 5.0])
    fd = np.gradient(a["s"], a["t"], axis=0)
    # away from the start transient, where s is smooth on the grid scale
    k = a["t"] > 0.2
    assert np.max(np.abs(fd[k] - a["sdot"][k])) < 1e-2 * np.max(np.abs(a["sdot"][k])) + 1e-3
    assert abs(run.INE - base.INE) > 1e-4 * base.INE
    # the amplitude is a parameter of the same integrator: zero amplitude gives the undisturbed run
    zero = loop.simulate(loop.spec.arm.masses, amplitude=[0.0, 0.0])
    assert zero.INE == pytest.approx(base.INE, rel=1e-6)


def test_noise_is_what_the_controller_sees_at_the_grid_points():
    spec = _spec(noise_q=(1e-6, 1e-6), noise_qdot=(1e-5, 1e-5), noise_seed=3)
    loop = _loop(spec, horizon=0.1)
    noise = noise_samples(spec.simulation, loop.tgrid.size)
    run = loop.simulate(spec.arm.masses)
    a = run.arrays
    u, _, _ = loop.law.function.map(loop.tgrid.size)((a["q"] + noise[:, :2]).T, (a["qdot"] + noise[:, 2:]).T,
                                                      a["r"].T, a["rdot"].T, a["rddot"].T)
    assert np.allclose(np.asarray(u).T, a["u"], rtol=1e-12, atol=1e-9)
    again = loop.simulate(spec.arm.masses)
    other = loop.simulate(spec.arm.masses, noise=noise_samples(spec.simulation, loop.tgrid.size, seed=4))
    assert again.INE == run.INE and other.INE != run.INE
    assert np.std(noise[:, 0]) == pytest.approx(1e-6, rel=0.1)


def test_chattering_share_of_two_tones_and_parseval():
    t = np.linspace(0.0, 2.0, 2001)[:-1]  # whole periods of both tones
    u = np.stack([3.0 * np.sin(2 * np.pi * 2.0 * t), 1.0 * np.sin(2 * np.pi * 50.0 * t)], 1)
    assert high_frequency_share(t, u, 10.0) == pytest.approx(1.0 / 10.0, rel=1e-9)
    assert high_frequency_share(t, u, 60.0) == pytest.approx(0.0, abs=1e-12)
    assert high_frequency_share(t, np.zeros_like(u), 10.0) == 0.0
    # total variation of A sin over whole periods: 4 A per period
    assert total_variation(u) == pytest.approx([3.0 * 4 * 4, 1.0 * 4 * 100], rel=1e-3)


def test_reachability_margin_is_the_worst_margin_of_the_grid_check():
    rng = np.random.default_rng(0)
    s, sdot = rng.normal(size=(200, 2)), rng.normal(size=(200, 2))
    t, eta, delta = np.arange(200.0), [0.1, 0.2], 0.5
    full = reachability(t, s, sdot, eta, delta)
    margin = reachability_margin(s, sdot, eta, delta)
    assert (margin > 0) == (full["count"] > 0)
    assert margin == pytest.approx(max(v["worst_margin"] for v in full["intervals"]))
    assert reachability_margin(0 * s, sdot, eta, delta) == float("-inf")
