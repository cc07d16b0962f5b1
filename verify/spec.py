"""The design specification: TOML in, validated frozen dataclasses out.

Every setting is a dataclass field whose ``metadata["doc"]`` says what it is; fields without a default are
mandatory. The paper's design (Table I, Table II) is the built-in default, :data:`DEFAULT_TOML`, and it goes
through the same loader as any user file.

A bad spec raises :class:`SpecError`, whose message is one line naming the field and the value.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "SpecError",
    "Link",
    "Payload",
    "Arm",
    "Uncertainty",
    "Controller",
    "BoundSettings",
    "Trajectory",
    "Simulation",
    "Spec",
    "DEFAULT_TOML",
    "default_spec",
    "load_spec",
    "parse_spec",
    "spec_from_dict",
    "spec_to_dict",
    "spec_sha256",
    "paper_class_violation",
    "require_paper_class",
    "MIN_LINKS",
    "MAX_LINKS",
    "FORMULATIONS",
    "CONTROLLERS",
]

FORMULATIONS = ("paper", "separated", "product")
CONTROLLERS = ("proposed", "componentwise", "vector")
MIN_LINKS, MAX_LINKS = 2, 6  # the n-link description: 2 to 6 joints


class SpecError(ValueError):
    """A spec that cannot be used; the message is one line naming the field and its value."""


def _doc(text: str, **kw: Any) -> Any:
    return field(metadata={"doc": text}, **kw)


@dataclass(frozen=True)
class Link:
    """One rigid link of the planar chain, base side at its joint, tip side at the next joint (or the tip)."""

    length: float = _doc("L_i: joint-to-joint length in m, in (0, 10].")
    mass: float = _doc("m_i: nominal mass in kg, in (0, 1000].")
    com: float | None = _doc(
        "r_i: centre of mass from the joint along the link in m, in [0, L_i]; default L_i (a point mass at the "
        "link's end, as in the paper).", default=None)
    inertia: float = _doc("I_i: rotational inertia about the centre of mass in kg·m², in [0, m_i·L_i²].",
                          default=0.0)
    viscous: float = _doc("b_i: viscous friction of the joint in N·m·s/rad, in [0, 1000].", default=0.0)
    coulomb: float = _doc("f_i: Coulomb friction of the joint in N·m, in [0, 1000].", default=0.0)

    def __post_init__(self) -> None:
        # one representation per design: a centre of mass at the link's end is the default, stored as None
        if self.com is not None and self.com == self.length:
            object.__setattr__(self, "com", None)

    @property
    def r(self) -> float:
        """The centre-of-mass distance r_i actually in force."""
        return self.length if self.com is None else self.com

    @property
    def is_point_mass(self) -> bool:
        """True for the paper's link: a point mass at its end, no rotational inertia, no friction."""
        return self.com is None and self.inertia == 0 and self.viscous == 0 and self.coulomb == 0


@dataclass(frozen=True)
class Payload:
    """A point mass carried at the tip of the last link."""

    mass: float = _doc("m_p: nominal payload mass in kg, in [0, 1000].", default=0.0)


@dataclass(frozen=True, init=False)
class Arm:
    """The planar serial arm: 2 to 6 revolute joints with parallel axes, base to tip.

    Two layouts describe it: the paper's ``[arm] lengths, masses`` (point masses at the link ends, paper Fig. 1)
    and one ``[[arm.link]]`` table per link. ``Arm(lengths=..., masses=...)`` builds the first;
    :attr:`lengths` and :attr:`masses` are views for either.
    """

    links: tuple[Link, ...] = _doc("The links, base to tip (TOML [[arm.link]]; or [arm] lengths and masses).")
    gravity: float = _doc("g in m/s² along −y of the base frame, in [0, 100]; 0 (default) = horizontal plane.",
                          default=0.0)
    payload: Payload = _doc("The payload at the tip (TOML [arm.payload]).", default=Payload())

    def __init__(self, links: tuple[Link, ...] = (), gravity: float = 0.0, payload: Payload = Payload(), *,
                 lengths: tuple[float, ...] | None = None, masses: tuple[float, ...] | None = None) -> None:
        links = tuple(links)
        if lengths is not None or masses is not None:
            # The paper's layout, or new lengths/masses for an existing description (dataclasses.replace).
            lengths = tuple(lengths) if lengths is not None else tuple(k.length for k in links)
            masses = tuple(masses) if masses is not None else tuple(k.mass for k in links)
            if len(masses) != len(lengths):
                raise SpecError(f"arm.masses = {_fmt(list(masses))}: expected one mass per length "
                                f"({len(lengths)})")
            if len(links) != len(lengths):
                links = tuple(Link(length=L, mass=m) for L, m in zip(lengths, masses))
            else:
                links = tuple(dataclasses.replace(k, length=L, mass=m) for k, L, m in zip(links, lengths, masses))
        object.__setattr__(self, "links", links)
        object.__setattr__(self, "gravity", gravity)
        object.__setattr__(self, "payload", payload)

    @property
    def n(self) -> int:
        """Number of joints (= links)."""
        return len(self.links)

    @property
    def lengths(self) -> tuple[float, ...]:
        """L_1..L_n in m (the paper's ``[arm] lengths``)."""
        return tuple(k.length for k in self.links)

    @property
    def masses(self) -> tuple[float, ...]:
        """Nominal m_1..m_n in kg (the paper's ``[arm] masses``, M̃1, M̃2)."""
        return tuple(k.mass for k in self.links)

    @property
    def is_point_mass(self) -> bool:
        """True when ``[arm] lengths, masses`` says it all: point masses at the link ends, no payload, no gravity."""
        return all(k.is_point_mass for k in self.links) and self.gravity == 0 and self.payload.mass == 0

    @property
    def is_point_mass_pair(self) -> bool:
        """The paper's arm (Fig. 1): two point masses at the link ends in a horizontal plane."""
        return self.n == 2 and self.is_point_mass


@dataclass(frozen=True, init=False)
class Uncertainty:
    """The uncertainty box the certificate covers (paper eq 6, extended to the n-link description).

    Relative entries are per link / joint; an omitted one is 0 (that quantity is exact). ``q2 = [lo, hi]`` is
    accepted for ``q = [[lo, hi]]`` (and :attr:`q2` reads the first range).
    """

    mass: tuple[float, ...] = _doc("c_i: |δm_i| ≤ c_i·m_i per link, each in [0, 1).")
    q: tuple[tuple[float, float], ...] = _doc(
        "Ranges [lo, hi] in rad of the relative angles q2..qn (n − 1 pairs, lo < hi, within [-2π, 2π]) that the "
        "bounds cover; `q2 = [lo, hi]` for n = 2.")
    inertia: tuple[float, ...] = _doc("|δI_i| ≤ c·I_i per link, each in [0, 1); default 0.", default=())
    payload: float = _doc("|δm_p| ≤ c·m_p, in [0, 1]; default 0.", default=0.0)
    friction: tuple[float, ...] = _doc(
        "Per joint, |δb_i| ≤ c·b_i and |δf_i| ≤ c·f_i, each in [0, 1]; default 0.", default=())
    disturbance: tuple[float, ...] = _doc(
        "Per joint, |d_i(t)| ≤ this in N·m for any disturbance signal, each in [0, 10000]; default 0.", default=())

    def __init__(self, mass: tuple[float, ...], q: tuple[tuple[float, float], ...] | None = None,
                 inertia: tuple[float, ...] = (), payload: float = 0.0, friction: tuple[float, ...] = (),
                 disturbance: tuple[float, ...] = (), *, q2: tuple[float, float] | None = None) -> None:
        if q2 is not None:  # the range of q2, here or in place of q's first (as dataclasses.replace passes both)
            q = (tuple(q2), *(tuple(q)[1:] if q is not None else ()))
        if q is None:
            raise SpecError("uncertainty.q: missing (required: ranges of q2..qn, or q2 = [lo, hi] for 2 links)")
        for name, value in (("mass", tuple(mass)), ("q", tuple(tuple(r) for r in q)), ("inertia", tuple(inertia)),
                            ("payload", payload), ("friction", tuple(friction)),
                            ("disturbance", tuple(disturbance))):
            object.__setattr__(self, name, value)

    @property
    def q2(self) -> tuple[float, float]:
        """The range of q2 (the paper's elbow angle)."""
        return self.q[0]


@dataclass(frozen=True)
class Controller:
    """The component-wise sliding-mode controller (paper eq 15-23, 26)."""

    lambda_: tuple[float, ...] = _doc("λ_i > 0, one per joint: sliding surfaces s = ė + λe (TOML key `lambda`).")
    eta: tuple[float, ...] = _doc("η_i > 0, one per joint: reaching margins in s_i·ṡ_i ≤ -η_i|s_i|.")
    tanh_slope: float = _doc("Slope of the smoothed switching law V = -K∘tanh(slope·s), > 0.")
    boundary_layer: float | None = _doc(
        "δ > 0: reaching is guaranteed only where |s_i| ≥ δ; default 3/tanh_slope.", default=None
    )
    formulation: str = _doc(
        "Formulation whose gains the `proposed` controller uses: paper, separated or product.", default="paper"
    )

    @property
    def delta(self) -> float:
        """The boundary layer δ actually in force."""
        return self.boundary_layer if self.boundary_layer is not None else 3.0 / self.tanh_slope

    @property
    def tau(self) -> float:
        """τ = tanh(slope·δ): the fraction of K the smoothed law delivers outside the boundary layer."""
        return math.tanh(self.tanh_slope * self.delta)


@dataclass(frozen=True)
class BoundSettings:
    """Tolerances and budget of the worst-case bounds (branch and bound)."""

    rel_tol: float = _doc("Stop when upper ≤ lower·(1 + rel_tol).", default=1e-6)
    abs_tol: float = _doc(
        "For entries with sup ≈ 0: stop when upper - lower ≤ abs_tol × largest entry of the matrix.", default=1e-6
    )
    max_boxes: int = _doc("Budget: boxes processed per bound before the gap reached is reported.", default=20000)
    starts: int = _doc("IPOPT multi-start: best sample points per objective, besides its best box corner.", default=4)


@dataclass(frozen=True)
class Trajectory:
    """A reference for the end effector in world coordinates (paper eq 24, 25; Table II)."""

    name: str = _doc("Name of the run, used in file names: letters, digits, '-' and '_'.")
    kind: str = _doc("circle (eq 24) or figure8 (eq 25).")
    center: tuple[float, float] = _doc("(x_dc, y_dc) in m.")
    tf: float = _doc("Duration t_f in s, > 0.")
    start: tuple[float, float] = _doc("Initial end-effector position (x0, y0) in m; the arm starts at rest.")
    radius: float | None = _doc("r_d in m (circle only).", default=None)
    length: float | None = _doc("l_d in m (figure8 only).", default=None)
    width: float | None = _doc("w_d in m (figure8 only).", default=None)
    elbow: str = _doc("Inverse-kinematics branch: positive (q2 in (0, π), the default) or negative.",
                      default="positive")


@dataclass(frozen=True)
class Simulation:
    """The closed-loop runs (paper Section IV)."""

    mass_scale: tuple[float, ...] = _doc(
        "True masses M_i·(1 + s) for each s listed: the paper's three cases.", default=(0.0, 0.27, -0.27)
    )
    controllers: tuple[str, ...] = _doc("Controllers to run: proposed, componentwise, vector.",
                                        default=CONTROLLERS)
    rtol: float = _doc("CVODES relative tolerance.", default=1e-8)
    atol: float = _doc("CVODES absolute tolerance.", default=1e-8)
    dt: float = _doc("Output grid step in s.", default=1e-3)
    componentwise_gain: tuple[float, float] | None = _doc(
        "U1, U2 of the relay baseline in N·m; default: sized by its existence condition.", default=None
    )
    vector_gain: float | None = _doc(
        "U0 of the unit-vector baseline in N·m; default: sized by its existence condition.", default=None
    )


def _paper_trajectories() -> tuple[Trajectory, ...]:
    """Table II's references, read from :data:`DEFAULT_TOML` so that the paper's values stand in one place."""
    tables = tomllib.loads(DEFAULT_TOML)["trajectory"]
    return tuple(_build(Trajectory, f"trajectory[{i}]", t) for i, t in enumerate(tables))


@dataclass(frozen=True)
class Spec:
    """A whole design: arm, uncertainty, controller, bound settings, references and simulation."""

    arm: Arm = _doc("The arm.")
    uncertainty: Uncertainty = _doc("The uncertainty box.")
    controller: Controller = _doc("The controller.")
    bounds: BoundSettings = _doc("Bound settings.", default_factory=BoundSettings)
    trajectory: tuple[Trajectory, ...] = _doc("References (TOML [[trajectory]]); default: the paper's two.",
                                              default_factory=_paper_trajectories)
    simulation: Simulation = _doc("Simulation settings.", default_factory=Simulation)

    def __post_init__(self) -> None:
        # an omitted per-link uncertainty is 0 for every link: stored filled, so that equal designs compare equal
        unc, n = self.uncertainty, self.arm.n
        fill = {k: (0.0,) * n for k in ("inertia", "friction", "disturbance") if getattr(unc, k) == ()}
        if fill:
            object.__setattr__(self, "uncertainty", dataclasses.replace(unc, **fill))

    def replace_uncertainty(self, c1: float, c2: float) -> Spec:
        """The same design with mass uncertainty (c1, c2)."""
        return dataclasses.replace(self, uncertainty=dataclasses.replace(self.uncertainty, mass=(c1, c2)))


DEFAULT_TOML = """\
# The design of the paper (Table I, Table II).
[arm]
lengths = [1.0, 1.0]      # L1, L2 in m
masses  = [10.0, 1.0]     # nominal M1, M2 in kg (point masses, planar, no gravity)

[uncertainty]
mass = [0.27, 0.27]       # c1, c2: |δm_i| ≤ c_i · M_i
q2   = [0.0, 3.141592653589793]   # elbow-angle range the bounds must cover, rad

[controller]
lambda = [5.0, 5.0]
eta    = [0.01, 0.01]
tanh_slope = 1000.0
# boundary_layer = 0.003  # default 3 / tanh_slope
# formulation = "paper"   # gains used by the `proposed` controller

[[trajectory]]
name = "circle"
kind = "circle"
center = [1.0, 1.0]
radius = 0.5
tf = 5.0
start = [1.3, 1.2]      # initial end-effector position

[[trajectory]]
name = "figure8"
kind = "figure8"
center = [1.0, 1.0]
length = 0.25
width = 0.25
tf = 5.0
start = [1.3, 1.0]

[simulation]
mass_scale = [0.0, 0.27, -0.27]   # true masses M_i·(1 + s): the paper's three cases
"""

_TOML_KEY = {"lambda_": "lambda"}


def _fmt(value: Any) -> str:
    try:
        return json.dumps(value, allow_nan=True, ensure_ascii=False)
    except (TypeError, ValueError):
        return repr(value)


def _number(path: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SpecError(f"{path} = {_fmt(value)}: expected a number")
    value = float(value)
    if not math.isfinite(value):
        raise SpecError(f"{path} = {_fmt(value)}: must be finite")
    return value


def _convert(path: str, annotation: str, value: Any) -> Any:
    """Convert a TOML value to the field's declared type (annotations are strings here)."""
    optional = annotation.endswith(" | None")
    base = annotation.removesuffix(" | None")
    if value is None and optional:
        return None
    if base == "float":
        return _number(path, value)
    if base == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise SpecError(f"{path} = {_fmt(value)}: expected an integer")
        return value
    if base == "str":
        if not isinstance(value, str):
            raise SpecError(f"{path} = {_fmt(value)}: expected a string")
        return value
    if base == "tuple[float, float]":
        if not isinstance(value, list) or len(value) != 2:
            raise SpecError(f"{path} = {_fmt(value)}: expected a list of 2 numbers")
        return tuple(_number(path, v) for v in value)
    if base == "tuple[float, ...]":
        if not isinstance(value, list) or not value:
            raise SpecError(f"{path} = {_fmt(value)}: expected a non-empty list of numbers")
        return tuple(_number(path, v) for v in value)
    if base == "tuple[tuple[float, float], ...]":
        if not isinstance(value, list) or not value or not all(isinstance(r, list) and len(r) == 2 for r in value):
            raise SpecError(f"{path} = {_fmt(value)}: expected a non-empty list of [lo, hi] pairs")
        return tuple(tuple(_number(path, v) for v in r) for r in value)
    if base == "tuple[str, ...]":
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            raise SpecError(f"{path} = {_fmt(value)}: expected a non-empty list of strings")
        return tuple(value)
    raise AssertionError(f"no converter for {annotation}")  # a programming error, not a user one


def _build(cls: type, path: str, table: Any) -> Any:
    if not isinstance(table, dict):
        raise SpecError(f"{path} = {_fmt(table)}: expected a table")
    fields = {_TOML_KEY.get(f.name, f.name): f for f in dataclasses.fields(cls)}
    for key in table:
        if key not in fields:
            raise SpecError(f"{path}.{key} = {_fmt(table[key])}: unknown key")
    kwargs = {}
    for key, f in fields.items():
        if key not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise SpecError(f"{path}.{key}: missing (required: {f.metadata['doc']})")
            continue
        kwargs[f.name] = _convert(f"{path}.{key}", f.type, table[key])
    return cls(**kwargs)


def _build_arm(table: Any) -> Arm:
    """[arm]: the paper's ``lengths, masses`` or one [[arm.link]] table per link, plus gravity and payload."""
    if not isinstance(table, dict):
        raise SpecError(f"arm = {_fmt(table)}: expected a table")
    for key in table:
        if key not in ("lengths", "masses", "link", "gravity", "payload"):
            raise SpecError(f"arm.{key} = {_fmt(table[key])}: unknown key")
    extra: dict[str, Any] = {}
    if "gravity" in table:
        extra["gravity"] = _number("arm.gravity", table["gravity"])
    if "payload" in table:
        extra["payload"] = _build(Payload, "arm.payload", table["payload"])
    count = f"expected {MIN_LINKS} to {MAX_LINKS}"
    if "link" in table:
        for key in ("lengths", "masses"):
            if key in table:
                raise SpecError(f"arm.{key} = {_fmt(table[key])}: give [arm] lengths/masses or [[arm.link]] "
                                "tables, not both")
        items = table["link"]
        if not isinstance(items, list) or not MIN_LINKS <= len(items) <= MAX_LINKS:
            raise SpecError(f"arm.link = {_fmt(items)}: {count} [[arm.link]] tables, base to tip")
        links = tuple(_build(Link, f"arm.link[{i}]", t) for i, t in enumerate(items))
        for i, k in enumerate(links):  # named here, where the layout is known; the rest in _validate_chain
            _check(0 < k.length <= 10, f"arm.link[{i}].length", k.length, "must be in (0, 10] m")
            _check(0 < k.mass <= 1000, f"arm.link[{i}].mass", k.mass, "must be in (0, 1000] kg")
        return Arm(links, **extra)
    values = {}
    for key in ("lengths", "masses"):
        if key not in table:
            raise SpecError(f"arm.{key}: missing (required: {key} of the links, or [[arm.link]] tables)")
        values[key] = _convert(f"arm.{key}", "tuple[float, ...]", table[key])
        _check(MIN_LINKS <= len(values[key]) <= MAX_LINKS, f"arm.{key}", list(values[key]), f"{count} numbers")
    return Arm(lengths=values["lengths"], masses=values["masses"], **extra)


def _build_uncertainty(table: Any) -> Uncertainty:
    """[uncertainty], with ``q2 = [lo, hi]`` accepted for ``q = [[lo, hi]]``."""
    if isinstance(table, dict) and "q2" in table:
        if "q" in table:
            raise SpecError(f"uncertainty.q2 = {_fmt(table['q2'])}: give q2 or q, not both")
        q2 = _convert("uncertainty.q2", "tuple[float, float]", table["q2"])
        table = {**{k: v for k, v in table.items() if k != "q2"}, "q": [list(q2)]}
    return _build(Uncertainty, "uncertainty", table)


def _check(cond: bool, path: str, value: Any, why: str) -> None:
    if not cond:
        raise SpecError(f"{path} = {_fmt(value)}: {why}")


def _validate_counts(spec: Spec) -> None:
    """One value per joint everywhere: checked before the ranges, which index them."""
    arm, unc, ctl = spec.arm, spec.uncertainty, spec.controller
    n = arm.n
    _check(MIN_LINKS <= n <= MAX_LINKS, "arm.link", n, f"{MIN_LINKS} to {MAX_LINKS} links are supported")
    per_joint = {"uncertainty.mass": unc.mass, "uncertainty.inertia": unc.inertia,
                 "uncertainty.friction": unc.friction, "uncertainty.disturbance": unc.disturbance,
                 "controller.lambda": ctl.lambda_, "controller.eta": ctl.eta}
    for path, v in per_joint.items():
        _check(len(v) == n, path, list(v), f"expected {n} values, one per link")
    _check(len(unc.q) == n - 1, "uncertainty.q", [list(r) for r in unc.q],
           f"expected {n - 1} ranges [lo, hi], of q2..q{n}")


def _validate_chain(spec: Spec) -> None:
    """Ranges of the n-link description (after the paper's fields, so that their errors name them first)."""
    arm, unc = spec.arm, spec.uncertainty
    _check(0 <= arm.gravity <= 100, "arm.gravity", arm.gravity, "must be in [0, 100] m/s²")
    _check(0 <= arm.payload.mass <= 1000, "arm.payload.mass", arm.payload.mass, "must be in [0, 1000] kg")
    for i, k in enumerate(arm.links):
        p = f"arm.link[{i}]"
        _check(0 <= k.r <= k.length, f"{p}.com", k.r, f"must be in [0, length = {k.length:g}] m")
        _check(0 <= k.inertia <= k.mass * k.length**2, f"{p}.inertia", k.inertia,
               f"must be in [0, mass·length² = {k.mass * k.length**2:g}] kg·m²")
        # M(q) is positive definite for every q iff each link's angular rate shows in its kinetic energy
        _check(k.mass * k.r**2 + k.inertia > 0, f"{p}.com", k.r, "with inertia 0 the centre of mass must be > 0 "
               "(else M(q) is singular)")
        _check(0 <= k.viscous <= 1000, f"{p}.viscous", k.viscous, "must be in [0, 1000] N·m·s/rad")
        _check(0 <= k.coulomb <= 1000, f"{p}.coulomb", k.coulomb, "must be in [0, 1000] N·m")
    for k, (lo, hi) in enumerate(unc.q[1:], start=1):
        _check(lo < hi, f"uncertainty.q[{k}]", [lo, hi], f"range of q{k + 2} must be non-empty: lo < hi")
    for k, (lo, hi) in enumerate(unc.q):
        _check(-2 * math.pi <= lo and hi <= 2 * math.pi, "uncertainty.q2" if k == 0 else f"uncertainty.q[{k}]",
               [lo, hi], "must lie within [-2π, 2π]")
    _check(all(0 <= v < 1 for v in unc.inertia), "uncertainty.inertia", list(unc.inertia),
           "each must be in [0, 1)")
    _check(0 <= unc.payload <= 1, "uncertainty.payload", unc.payload, "must be in [0, 1]")
    _check(all(0 <= v <= 1 for v in unc.friction), "uncertainty.friction", list(unc.friction),
           "each must be in [0, 1]")
    _check(all(0 <= v <= 1e4 for v in unc.disturbance), "uncertainty.disturbance", list(unc.disturbance),
           "each must be in [0, 10000] N·m")


def _validate(spec: Spec) -> None:
    _validate_counts(spec)
    arm, unc, ctl, bnd, sim = spec.arm, spec.uncertainty, spec.controller, spec.bounds, spec.simulation
    _check(all(v > 0 for v in arm.lengths), "arm.lengths", list(arm.lengths), "lengths must be > 0")
    _check(all(v > 0 for v in arm.masses), "arm.masses", list(arm.masses), "masses must be > 0")
    _check(all(0 <= v < 1 for v in unc.mass), "uncertainty.mass", list(unc.mass), "each c_i must be in [0, 1)")
    _check(unc.q2[0] < unc.q2[1], "uncertainty.q2", list(unc.q2), "range must be non-empty: lo < hi")
    _check(all(v > 0 for v in ctl.lambda_), "controller.lambda", list(ctl.lambda_), "must be > 0")
    _check(all(v > 0 for v in ctl.eta), "controller.eta", list(ctl.eta), "must be > 0")
    _check(ctl.tanh_slope > 0, "controller.tanh_slope", ctl.tanh_slope, "must be > 0")
    if ctl.boundary_layer is not None:
        _check(ctl.boundary_layer > 0, "controller.boundary_layer", ctl.boundary_layer, "must be > 0")
    _check(ctl.formulation in FORMULATIONS, "controller.formulation", ctl.formulation,
           f"must be one of {', '.join(FORMULATIONS)}")
    _check(0 < bnd.rel_tol < 1, "bounds.rel_tol", bnd.rel_tol, "must be in (0, 1)")
    _check(0 < bnd.abs_tol < 1, "bounds.abs_tol", bnd.abs_tol, "must be in (0, 1)")
    _check(bnd.max_boxes > 0, "bounds.max_boxes", bnd.max_boxes, "must be > 0")
    _check(bnd.starts >= 0, "bounds.starts", bnd.starts, "must be >= 0")
    names = [t.name for t in spec.trajectory]
    for i, t in enumerate(spec.trajectory):
        p = f"trajectory[{i}]"
        _check(t.name.replace("-", "").replace("_", "").isalnum(), f"{p}.name", t.name,
               "use letters, digits, '-' and '_'")
        _check(names.count(t.name) == 1, f"{p}.name", t.name, "names must be unique")
        _check(t.kind in ("circle", "figure8"), f"{p}.kind", t.kind, "must be circle or figure8")
        _check(t.tf > 0, f"{p}.tf", t.tf, "must be > 0")
        _check(t.elbow in ("positive", "negative"), f"{p}.elbow", t.elbow, "must be positive or negative")
        if t.kind == "circle":
            _check(t.radius is not None and t.radius > 0, f"{p}.radius", t.radius, "a circle needs radius > 0")
            _check(t.length is None and t.width is None, f"{p}.length", t.length, "not a circle's key")
        else:
            _check(t.length is not None and t.length > 0, f"{p}.length", t.length, "figure8 needs length > 0")
            _check(t.width is not None and t.width > 0, f"{p}.width", t.width, "figure8 needs width > 0")
            _check(t.radius is None, f"{p}.radius", t.radius, "not a figure8's key")
    _check(all(-1 < s for s in sim.mass_scale), "simulation.mass_scale", list(sim.mass_scale),
           "each scale must be > -1 (masses stay positive)")
    for c in sim.controllers:
        _check(c in CONTROLLERS, "simulation.controllers", list(sim.controllers),
               f"unknown controller {c!r}; known: {', '.join(CONTROLLERS)}")
    _check(sim.rtol > 0 and sim.atol > 0, "simulation.rtol", [sim.rtol, sim.atol], "tolerances must be > 0")
    _check(sim.dt > 0, "simulation.dt", sim.dt, "must be > 0")
    if sim.componentwise_gain is not None:
        _check(all(v > 0 for v in sim.componentwise_gain), "simulation.componentwise_gain",
               list(sim.componentwise_gain), "must be > 0")
    if sim.vector_gain is not None:
        _check(sim.vector_gain > 0, "simulation.vector_gain", sim.vector_gain, "must be > 0")
    _validate_chain(spec)


def parse_spec(text: str, source: str = "spec") -> Spec:
    """Parse and validate TOML text; raise :class:`SpecError` on any problem."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source}: not valid TOML: {str(exc).splitlines()[0]}") from None
    return spec_from_dict(data)


def spec_from_dict(data: dict[str, Any]) -> Spec:
    """Validate plain data keyed as in TOML (e.g. :func:`spec_to_dict`'s output; None means absent)."""

    def drop_none(obj: Any) -> Any:
        if isinstance(obj, dict):
            return {k: drop_none(v) for k, v in obj.items() if v is not None}
        if isinstance(obj, list):
            return [drop_none(v) for v in obj]
        return obj

    data = drop_none(data)
    if not isinstance(data, dict):
        raise SpecError(f"spec = {_fmt(data)}: expected a table")
    known = {_TOML_KEY.get(f.name, f.name): f for f in dataclasses.fields(Spec)}
    for key in data:
        if key not in known:
            raise SpecError(f"{key} = {_fmt(data[key])}: unknown section")
    kwargs: dict[str, Any] = {}
    for key, f in known.items():
        if key not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise SpecError(f"[{key}]: missing section")
            continue
        if key == "trajectory":
            items = data[key]
            if not isinstance(items, list) or not items:
                raise SpecError(f"trajectory = {_fmt(items)}: expected one or more [[trajectory]] tables")
            kwargs[key] = tuple(_build(Trajectory, f"trajectory[{i}]", t) for i, t in enumerate(items))
        else:
            build = {"arm": _build_arm, "uncertainty": _build_uncertainty}.get(key)
            kwargs[key] = build(data[key]) if build else _build(globals()[f.type], key, data[key])
    spec = Spec(**kwargs)
    _validate(spec)
    return spec


def load_spec(path: str | Path | None) -> Spec:
    """Load a spec file, or the built-in default when ``path`` is None."""
    if path is None:
        return default_spec()
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"{path}: cannot read: {exc.strerror if isinstance(exc, OSError) else exc}") from None
    return parse_spec(text, str(path))


def default_spec() -> Spec:
    """The paper's design (Table I, Table II)."""
    return parse_spec(DEFAULT_TOML, "default")


def spec_to_dict(spec: Spec) -> dict[str, Any]:
    """The spec as plain JSON-able data, keyed as in TOML (``lambda``, not ``lambda_``)."""

    def conv(obj: Any) -> Any:
        if isinstance(obj, Arm | Uncertainty):
            return _compact(obj, conv)
        if dataclasses.is_dataclass(obj):
            return {_TOML_KEY.get(f.name, f.name): conv(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
        if isinstance(obj, tuple | list):
            return [conv(v) for v in obj]
        return obj

    return conv(spec)


def _compact(obj: Arm | Uncertainty, conv: Any) -> dict[str, Any]:
    """[arm] and [uncertainty] keyed as a user writes them, extras only when not at their defaults.

    So the paper's design keeps the layout (and hash) it had before the n-link description existed.
    """
    if isinstance(obj, Arm):
        if all(k.is_point_mass for k in obj.links):
            out: dict[str, Any] = {"lengths": list(obj.lengths), "masses": list(obj.masses)}
        else:
            out = {"link": [{**conv(k), "com": k.r} for k in obj.links]}
        if obj.gravity != 0:
            out["gravity"] = obj.gravity
        if obj.payload.mass != 0:
            out["payload"] = conv(obj.payload)
        return out
    out = {"mass": list(obj.mass)}
    if len(obj.q) == 1:
        out["q2"] = list(obj.q[0])
    else:
        out["q"] = [list(r) for r in obj.q]
    for key in ("inertia", "friction", "disturbance"):
        if any(v != 0 for v in getattr(obj, key)):
            out[key] = list(getattr(obj, key))
    if obj.payload != 0:
        out["payload"] = obj.payload
    return out


def paper_class_violation(spec: Spec) -> str | None:
    """Why ``spec`` is outside the paper's model class, or None when it is inside.

    The class: two point masses at the link ends, horizontal plane, the masses the only uncertain numbers.
    Returns one line naming the first field outside it. The one place that says what the 2-link engine handles.
    """
    arm, unc = spec.arm, spec.uncertainty
    if arm.n != 2:
        return f"arm.link = {arm.n} links"
    if arm.gravity != 0:
        return f"arm.gravity = {_fmt(arm.gravity)}"
    if arm.payload.mass != 0:
        return f"arm.payload.mass = {_fmt(arm.payload.mass)}"
    for i, k in enumerate(arm.links):
        if k.com is not None:
            return f"arm.link[{i}].com = {_fmt(k.com)}"
        for key in ("inertia", "viscous", "coulomb"):
            if getattr(k, key) != 0:
                return f"arm.link[{i}].{key} = {_fmt(getattr(k, key))}"
    for key in ("inertia", "friction", "disturbance"):
        if any(v != 0 for v in getattr(unc, key)):
            return f"uncertainty.{key} = {_fmt(list(getattr(unc, key)))}"
    if unc.payload != 0:
        return f"uncertainty.payload = {_fmt(unc.payload)}"
    return None


def require_paper_class(spec: Spec) -> Spec:
    """``spec`` itself if :func:`paper_class_violation` finds nothing; else :class:`SpecError` (one line)."""
    why = paper_class_violation(spec)
    if why is not None:
        raise SpecError(f"{why}: outside the paper's model class (2 point masses, no gravity, masses the only "
                        "uncertainty), the only one the bound engine handles so far")
    return spec


def spec_sha256(spec: Spec) -> str:
    """Hash of the canonical JSON of the validated spec: equal designs hash equal whatever their layout."""
    text = json.dumps(spec_to_dict(spec), sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()
