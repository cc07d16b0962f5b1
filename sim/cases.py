"""Parameter points of the closed-loop runs: the spec's named cases, or its default ones.

A point is the run's true arm: π = (m_1..m_n, I_1..I_n, m_p) and φ = (b_1..b_n, f_1..f_n) at physical values
(:func:`verify.chain.parameter_names` order), each nominal·(1 + offset). Which points a spec runs:

* ``[[simulation.case]]`` tables when the spec has any (offsets per parameter, omitted ones 0; on the paper's arm
  a case with equal mass offsets s also carries ``mass_scale`` = s);
* else, for an arm of the paper's class (two point masses, masses the only uncertainty; ``simulation.mass_scale``):
  one case per s listed, every mass scaled by (1 + s), named by :func:`mass_tag` (p0, p27, m27), so that the
  paper's design keeps its 18 runs and their names;
* else ``nominal``, ``low`` and ``high``: every uncertain parameter at nominal, at the low and at the high end of
  its box. π enters M, N and g linearly and φ enters F linearly, so the two corners are where the model is lightest
  and heaviest (with the least and most friction): the cheapest choice that still exercises both ends of every
  range. Other points (the paper's ±27 %, any named point) are named as cases;
* ``simulation.vertices = true`` adds every vertex of the box (at most 64, i.e. 6 uncertain parameters: a larger
  box is refused by the spec, name its points as cases instead).

A point lies in the certified parameter box when every offset is within the spec's relative uncertainty
(|offset_k| ≤ c_k); a parameter whose nominal is 0 is 0 whatever its offset, so it is always inside.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from verify.chain import parameter_names
from verify.spec import Spec, paper_class_violation, uncertain_parameters

__all__ = ["Point", "points", "point_at", "vertices", "mass_tag", "point_from_masses", "friction_names",
           "offsets_in_box"]


def mass_tag(mass_scale: float) -> str:
    """'p0', 'p27', 'm27', 'p12d5' for s = 0, 0.27, -0.27, 0.125."""
    pct = f"{abs(mass_scale) * 100:.6f}".rstrip("0").rstrip(".")
    return ("m" if mass_scale < 0 else "p") + pct.replace(".", "d")


def friction_names(n: int) -> tuple[str, ...]:
    """Names of φ = (b_1..b_n, f_1..f_n), as in :func:`verify.chain.friction_basis`."""
    return (*(f"b{i + 1}" for i in range(n)), *(f"fc{i + 1}" for i in range(n)))


@dataclass(frozen=True)
class Point:
    """One parameter point: ``name`` (the run-name tag), relative offsets and the physical π, φ.

    ``offsets`` is (mass (n), inertia (n), payload (1), friction (n)); ``mass_scale`` is the paper's s for a point
    of ``simulation.mass_scale``, else None.
    """

    name: str
    offsets: np.ndarray
    pi: np.ndarray
    phi: np.ndarray
    mass_scale: float | None = None

    def masses(self) -> np.ndarray:
        """m_1..m_n of the point."""
        return self.pi[:(self.pi.size - 1) // 2]

    def document(self) -> dict:
        """The JSON-able description of the point for metrics.json: its π and φ by name."""
        n = (self.pi.size - 1) // 2
        return {"case": self.name, "pi": dict(zip(parameter_names(n), map(float, self.pi), strict=True)),
                "phi": dict(zip(friction_names(n), map(float, self.phi), strict=True))}


def _nominal(spec: Spec) -> tuple[np.ndarray, np.ndarray]:
    arm = spec.arm
    pi = np.array([*arm.masses, *(k.inertia for k in arm.links), arm.payload.mass], dtype=float)
    phi = np.array([*(k.viscous for k in arm.links), *(k.coulomb for k in arm.links)], dtype=float)
    return pi, phi


def _radii(spec: Spec) -> np.ndarray:
    """The relative uncertainties c in the layout of :attr:`Point.offsets`."""
    unc = spec.uncertainty
    return np.array([*unc.mass, *unc.inertia, unc.payload, *unc.friction], dtype=float)


def point_at(spec: Spec, name: str, offsets, mass_scale: float | None = None) -> Point:
    """The point ``name`` at relative ``offsets`` (layout of :attr:`Point.offsets`) from nominal."""
    n = spec.arm.n
    offsets = np.asarray(offsets, dtype=float)
    pi_o, phi_o = _nominal(spec)
    pi = pi_o * (1.0 + offsets[:2 * n + 1])
    fric = offsets[2 * n + 1:]
    phi = phi_o * (1.0 + np.concatenate([fric, fric]))
    return Point(name, offsets, pi, phi, mass_scale)


def offsets_in_box(spec: Spec, offsets) -> bool:
    """True when every relative offset whose parameter is not 0 is within the spec's relative uncertainty."""
    pi_o, phi_o = _nominal(spec)
    n = spec.arm.n
    nonzero = np.concatenate([pi_o != 0, (phi_o[:n] != 0) | (phi_o[n:] != 0)])
    return bool(np.all((np.abs(np.asarray(offsets, dtype=float)) <= _radii(spec)) | ~nonzero))


def point_from_masses(spec: Spec, masses, name: str | None = None, mass_scale: float | None = None) -> Point:
    """The point with masses ``masses`` (n,) and every other parameter nominal."""
    n = spec.arm.n
    masses = np.asarray(masses, dtype=float).reshape(n)
    offsets = np.zeros(3 * n + 1)
    offsets[:n] = masses / np.asarray(spec.arm.masses, dtype=float) - 1.0
    point = point_at(spec, name or "masses", offsets, mass_scale)
    pi = point.pi.copy()
    pi[:n] = masses  # exactly the masses asked for (not nominal·(1 + masses/nominal - 1))
    return Point(point.name, offsets, pi, point.phi, mass_scale)


def points(spec: Spec) -> list[Point]:
    """The parameter points a spec runs, in order (module docstring), then the box vertices if asked for."""
    return _named(spec) + (vertices(spec) if spec.simulation.vertices else [])


def _named(spec: Spec) -> list[Point]:
    n = spec.arm.n
    sim = spec.simulation
    paper = paper_class_violation(spec) is None
    if sim.cases:
        # on the paper's arm a case that scales every mass alike is also a mass scale s (the paper's report key)
        return [point_at(spec, c.name, [*c.mass, *c.inertia, c.payload, *c.friction],
                         float(c.mass[0]) if paper and len(set(c.mass)) == 1 else None) for c in sim.cases]
    if paper:
        nominal = np.asarray(spec.arm.masses, dtype=float)
        out = []
        for s in sim.mass_scale:
            offsets = np.zeros(3 * n + 1)
            offsets[:n] = s
            p = point_at(spec, mass_tag(s), offsets, float(s))
            pi = p.pi.copy()
            pi[:n] = nominal * (1.0 + s)  # the masses as the paper's runs computed them
            out.append(Point(p.name, offsets, pi, p.phi, float(s)))
        return out
    c = _radii(spec)
    return [point_at(spec, "nominal", np.zeros_like(c)), point_at(spec, "low", -c), point_at(spec, "high", c)]


def vertices(spec: Spec) -> list[Point]:
    """Every vertex of the box over the uncertain parameters (:func:`verify.spec.uncertain_parameters`), named
    ``vtx-`` + one letter per parameter (l: low end, h: high end)."""
    c = _radii(spec)
    active = uncertain_parameters(spec)
    out = []
    for signs in itertools.product((-1.0, 1.0), repeat=len(active)):
        offsets = np.zeros_like(c)
        offsets[active] = np.asarray(signs) * c[active]
        out.append(point_at(spec, "vtx-" + "".join("h" if v > 0 else "l" for v in signs), offsets))
    return out
