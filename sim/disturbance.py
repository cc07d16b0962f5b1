"""Torque disturbance d(t) and measurement noise of a run (``[simulation]`` of the spec).

Disturbance, added to the control torque in the plant M q̈ + N + g + F = u + d(t), per joint i with peak a_i:

``constant``  d_i = a_i;  ``step``  d_i = a_i for t ≥ t_s, else 0;  ``sine``  d_i = a_i sin(2π f t);
``random``    band-limited random: d_i = (a_i / K) Σ_k sin(2π f_k t + φ_ik), f_k = k f / K, k = 1..K (K = 8),
with phases φ uniform on [0, 2π) from a seeded generator. So |d_i(t)| ≤ |a_i| for every kind and every t, which is
what the certified claims need (|d| within ``uncertainty.disturbance``).

The signal is one CasADi expression of (t, a, φ): the integrator gets a and φ as parameters, so one integrator
serves every amplitude and realisation, and the same expression is evaluated on the output grid for the outputs.

Measurement noise: the controller sees q + n_q(t) and q̇ + n_q̇(t). n is white Gaussian, one sample per output
grid point (standard deviations ``noise_q``, ``noise_qdot``), **linearly interpolated** between samples. The
interpolation (rather than a zero-order hold) keeps the right-hand side continuous, so CVODES need not restart at
each of the thousands of sample times; at the grid points, where the metrics are read, the controller sees
exactly the samples.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from verify.spec import Simulation

__all__ = ["Disturbance", "TONES", "noise_samples", "noise_interpolant"]

TONES = 8
"""Tones K of the band-limited random disturbance."""


@dataclass(frozen=True)
class Disturbance:
    """The disturbance named by a spec's ``[simulation]``: its kind and the settings that are not parameters.

    The amplitude a (n,) and the phases φ (n, K) are parameters of the expression, defaulting to the spec's
    amplitude and the phases of its seed.
    """

    kind: str
    amplitude: tuple[float, ...]
    frequency: float
    start: float
    seed: int

    @classmethod
    def from_spec(cls, sim: Simulation) -> Disturbance:
        return cls(sim.disturbance, tuple(sim.disturbance_amplitude), sim.disturbance_frequency,
                   sim.disturbance_start, sim.disturbance_seed)

    @property
    def n(self) -> int:
        """Joints."""
        return len(self.amplitude)

    @property
    def active(self) -> bool:
        return self.kind != "none"

    @property
    def n_params(self) -> int:
        """Length of the parameter vector (a, φ) the expression takes: 0 when there is no disturbance."""
        if not self.active:
            return 0
        return self.n * (1 + (TONES if self.kind == "random" else 0))

    def phases(self, seed: int | None = None) -> np.ndarray:
        """φ (n, K) uniform on [0, 2π) from ``seed`` (default: the spec's); empty unless ``random``."""
        if self.kind != "random":
            return np.zeros((self.n, 0))
        rng = np.random.default_rng(self.seed if seed is None else int(seed))
        return rng.uniform(0.0, 2.0 * np.pi, size=(self.n, TONES))

    def params(self, amplitude=None, seed: int | None = None) -> np.ndarray:
        """The parameter vector (a, φ flattened row-major) for the expression."""
        if not self.active:
            return np.zeros(0)
        a = np.asarray(self.amplitude if amplitude is None else amplitude, dtype=float).reshape(self.n)
        return np.concatenate([a, self.phases(seed).ravel()])

    def expression(self, t, p):
        """d(t) as a CasADi n-vector; ``p`` is the (symbolic) parameter vector of :meth:`params`."""
        n = self.n
        if not self.active:
            return ca.DM.zeros(n)
        a = p[:n]
        if self.kind == "constant":
            return a
        if self.kind == "step":
            return ca.if_else(t >= self.start, 1.0, 0.0) * a
        w = 2.0 * np.pi * self.frequency
        if self.kind == "sine":
            return a * ca.sin(w * t)
        # random: the multisine; row i of φ holds joint i's phases
        k = ca.DM(np.arange(1, TONES + 1) / TONES)
        rows = [ca.sum1(ca.sin(w * k * t + p[n + i * TONES:n + (i + 1) * TONES])) for i in range(n)]
        return a * ca.vertcat(*rows) / TONES

    def evaluate(self, t: np.ndarray, p: np.ndarray) -> np.ndarray:
        """d on the times ``t`` (N,) as (N, n), from the same expression as the integrator's."""
        t = np.asarray(t, dtype=float)
        if not self.active:
            return np.zeros((t.size, self.n))
        return np.asarray(self._function.map(t.size)(t[None, :], np.asarray(p, dtype=float))).T

    @functools.cached_property
    def _function(self) -> ca.Function:
        """(t, p) -> d, built once per disturbance (a closed loop evaluates it after every run)."""
        ts, ps = ca.SX.sym("t"), ca.SX.sym("p", self.n_params)
        return ca.Function("d", [ts, ps], [self.expression(ts, ps)])


def noise_samples(sim: Simulation, n: int, seed: int | None = None, level: float = 1.0) -> np.ndarray:
    """Noise (N, 2n) on q_1..q_n, q̇_1..q̇_n at the N = ``n`` output grid points: ``level`` × the spec's standard
    deviations."""
    std = level * np.concatenate([sim.noise_q, sim.noise_qdot])
    rng = np.random.default_rng(sim.noise_seed if seed is None else int(seed))
    return rng.standard_normal((n, std.size)) * std[None, :]


def noise_interpolant(tgrid: np.ndarray, width: int = 4) -> ca.Function:
    """(t, values (width N,)) -> the linear interpolation (width,) of samples ``values`` (row-major (N, width))
    at t; width = 2n."""
    return ca.interpolant("noise", "linear", [np.asarray(tgrid, dtype=float)], width)
