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
    "FORMULATIONS",
    "CONTROLLERS",
]

FORMULATIONS = ("paper", "separated", "product")
CONTROLLERS = ("proposed", "componentwise", "vector")


class SpecError(ValueError):
    """A spec that cannot be used; the message is one line naming the field and its value."""


@dataclass(frozen=True)
class Range:
    """The physically sane range of a number field; the spec refuses a value outside it.

    ``lo``/``hi`` are inclusive unless ``hi_open``; ``text`` overrides how the range is written (e.g. with π).
    """

    lo: float
    hi: float
    unit: str = ""
    hi_open: bool = False
    text: str = ""

    def __contains__(self, v: float) -> bool:
        return self.lo <= v and (v < self.hi if self.hi_open else v <= self.hi)

    def __str__(self) -> str:
        body = self.text or f"[{self.lo:g}, {self.hi:g}{')' if self.hi_open else ']'}"
        return f"{body} {self.unit}".rstrip()


def _doc(text: str, sane: Range | None = None, **kw: Any) -> Any:
    """A field with its doc and, for a number, its sane range (also written into the doc)."""
    doc = text if sane is None else f"{text} Range: {sane}."
    return field(metadata={"doc": doc, "range": sane}, **kw)


# The sane ranges (README "Input ranges and refusals" lists the same). They are wide enough for any laboratory or
# industrial arm and narrow enough that every downstream float stays finite and every loop stays bounded.
LENGTH = Range(1e-3, 1e3, "m")
MASS = Range(1e-3, 1e4, "kg")
TWO_PI = 2 * math.pi
Q2 = Range(-2 * TWO_PI, 2 * TWO_PI, "rad", text="[-4π, 4π]")
POSITION = Range(-1e3, 1e3, "m")
GAIN = Range(1e-6, 1e9, "N·m")
MAX_SAMPLES = 10**6  # output samples per run, tf / dt (the dt doc says 10^6)
MAX_MASS_CASES = 100
MAX_TRAJECTORIES = 20
MAX_NAME = 64


@dataclass(frozen=True)
class Arm:
    """The planar two-link arm with point masses at the link ends (paper Fig. 1, no gravity)."""

    lengths: tuple[float, float] = _doc("L1, L2: link lengths in m.", LENGTH)
    masses: tuple[float, float] = _doc("Nominal M1, M2 (the paper's M̃1, M̃2) in kg.", MASS)


@dataclass(frozen=True)
class Uncertainty:
    """The uncertainty box the certificate covers (paper eq 6)."""

    mass: tuple[float, float] = _doc("c1, c2: |δm_i| ≤ c_i·M̃_i.", Range(0.0, 1.0, hi_open=True))
    q2: tuple[float, float] = _doc("Elbow-angle range [lo, hi] in rad that the bounds cover, lo < hi, "
                                   "hi - lo ≤ 2π (one period is every angle).", Q2)


@dataclass(frozen=True)
class Controller:
    """The component-wise sliding-mode controller (paper eq 15-23, 26)."""

    lambda_: tuple[float, float] = _doc("λ1, λ2: sliding surfaces s = ė + λe (TOML key `lambda`).",
                                     Range(1e-3, 1e4, "1/s"))
    eta: tuple[float, float] = _doc("η1, η2: reaching margins in s_i·ṡ_i ≤ -η_i|s_i|.", Range(1e-9, 1e6, "rad/s²"))
    tanh_slope: float = _doc("Slope of the smoothed switching law V = -K∘tanh(slope·s).", Range(1.0, 1e6, "s/rad"))
    boundary_layer: float | None = _doc(
        "δ: reaching is guaranteed only where |s_i| ≥ δ; default 3/tanh_slope.", Range(1e-9, 1e3, "rad/s"),
        default=None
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

    rel_tol: float = _doc("Stop when upper ≤ lower·(1 + rel_tol).", Range(1e-12, 0.5), default=1e-6)
    abs_tol: float = _doc(
        "For entries with sup ≈ 0: stop when upper - lower ≤ abs_tol × largest entry of the matrix.",
        Range(1e-12, 0.5), default=1e-6
    )
    max_boxes: int = _doc("Budget: boxes processed per bound before the gap reached is reported.",
                          Range(1, 10**7, text="[1, 10^7]"), default=20000)
    starts: int = _doc("IPOPT multi-start: best sample points per objective, besides its best box corner.",
                       Range(0, 100), default=4)


@dataclass(frozen=True)
class Trajectory:
    """A reference for the end effector in world coordinates (paper eq 24, 25; Table II)."""

    name: str = _doc(f"Name of the run, used in file names: letters, digits, '-' and '_', at most {MAX_NAME} "
                     "characters.")
    kind: str = _doc("circle (eq 24) or figure8 (eq 25).")
    center: tuple[float, float] = _doc("(x_dc, y_dc) in m.", POSITION)
    tf: float = _doc("Duration t_f in s.", Range(1e-2, 1e4, "s"))
    start: tuple[float, float] = _doc("Initial end-effector position (x0, y0) in m; the arm starts at rest.", POSITION)
    radius: float | None = _doc("r_d in m (circle only).", LENGTH, default=None)
    length: float | None = _doc("l_d in m (figure8 only).", LENGTH, default=None)
    width: float | None = _doc("w_d in m (figure8 only).", LENGTH, default=None)
    elbow: str = _doc("Inverse-kinematics branch: positive (q2 in (0, π), the default) or negative.",
                      default="positive")


@dataclass(frozen=True)
class Simulation:
    """The closed-loop runs (paper Section IV)."""

    mass_scale: tuple[float, ...] = _doc(
        f"True masses M_i·(1 + s) for each s listed (at most {MAX_MASS_CASES}): the paper's three cases.",
        Range(-0.99, 10.0), default=(0.0, 0.27, -0.27)
    )
    controllers: tuple[str, ...] = _doc("Controllers to run: proposed, componentwise, vector.",
                                        default=CONTROLLERS)
    rtol: float = _doc("CVODES relative tolerance.", Range(1e-14, 0.1), default=1e-8)
    atol: float = _doc("CVODES absolute tolerance.", Range(1e-14, 1.0), default=1e-8)
    dt: float = _doc("Output grid step in s; at most t_f and at least t_f / 10^6 (samples per run).",
               Range(1e-6, 1e3, "s"), default=1e-3)
    componentwise_gain: tuple[float, float] | None = _doc(
        "U1, U2 of the relay baseline in N·m; default: sized by its existence condition.", GAIN, default=None
    )
    vector_gain: float | None = _doc(
        "U0 of the unit-vector baseline in N·m; default: sized by its existence condition.", GAIN, default=None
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
    """The value as it reads in the spec, cut short so that the error stays one readable line."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**20:
        return f"{str(value)[:12]}... ({len(str(abs(value)))}-digit integer)"  # < 4300 digits: tomllib limit
    try:
        text = json.dumps(value, allow_nan=True, ensure_ascii=False)
    except (TypeError, ValueError, RecursionError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _number(path: str, value: Any, integer: bool = False) -> float | int:
    if isinstance(value, bool) or not isinstance(value, int if integer else int | float):
        raise SpecError(f"{path} = {_fmt(value)}: expected {'an integer' if integer else 'a number'}")
    if integer:
        return value
    try:
        value = float(value)
    except OverflowError:  # an integer beyond binary64
        raise SpecError(f"{path} = {_fmt(value)}: too large a number") from None
    if not math.isfinite(value):
        raise SpecError(f"{path} = {_fmt(value)}: must be finite")
    return value


def _in_range(path: str, value: float | int, sane: Range | None) -> float | int:
    if sane is not None and value not in sane:
        raise SpecError(f"{path} = {_fmt(value)}: out of range {sane}")
    return value


def _numbers(path: str, value: Any, n: int | None, sane: Range | None) -> tuple[float, ...]:
    """A list of ``n`` numbers (any positive count when None), each checked with its index in the path."""
    if not isinstance(value, list) or (len(value) != n if n else not value):
        want = f"a list of {n} numbers" if n else "a non-empty list of numbers"
        raise SpecError(f"{path} = {_fmt(value)}: expected {want}")
    return tuple(_in_range(f"{path}[{i}]", _number(f"{path}[{i}]", v), sane) for i, v in enumerate(value))


def _convert(path: str, annotation: str, value: Any, sane: Range | None = None) -> Any:
    """Convert a TOML value to the field's declared type (annotations are strings here) within its range."""
    optional = annotation.endswith(" | None")
    base = annotation.removesuffix(" | None")
    if value is None and optional:
        return None
    if base in ("float", "int"):
        return _in_range(path, _number(path, value, integer=base == "int"), sane)
    if base == "str":
        if not isinstance(value, str):
            raise SpecError(f"{path} = {_fmt(value)}: expected a string")
        return value
    if base == "tuple[float, float]":
        return _numbers(path, value, 2, sane)
    if base == "tuple[float, ...]":
        return _numbers(path, value, None, sane)
    if base == "tuple[str, ...]":
        if not isinstance(value, list) or not value:
            raise SpecError(f"{path} = {_fmt(value)}: expected a non-empty list of strings")
        for i, v in enumerate(value):
            if not isinstance(v, str):
                raise SpecError(f"{path}[{i}] = {_fmt(v)}: expected a string")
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
        kwargs[f.name] = _convert(f"{path}.{key}", f.type, table[key], f.metadata.get("range"))
    return cls(**kwargs)


def _check(cond: bool, path: str, value: Any, why: str) -> None:
    if not cond:
        raise SpecError(f"{path} = {_fmt(value)}: {why}")


def _validate(spec: Spec) -> None:
    """The checks that involve more than one number; each number's own range was checked by :func:`_build`."""
    unc, ctl, sim = spec.uncertainty, spec.controller, spec.simulation
    lo, hi = unc.q2
    _check(lo < hi, "uncertainty.q2", list(unc.q2), "range must be non-empty: lo < hi")
    # wider than one period is the same set of angles as one period: refuse rather than bisect a huge range
    _check(hi - lo <= TWO_PI, "uncertainty.q2", list(unc.q2),
           f"wider than one period 2π (the same angles as [{lo:g}, {lo:g} + 2π]): give at most 2π")
    _check(ctl.formulation in FORMULATIONS, "controller.formulation", ctl.formulation,
           f"must be one of {', '.join(FORMULATIONS)}")
    _check(len(spec.trajectory) <= MAX_TRAJECTORIES, "trajectory", len(spec.trajectory),
           f"at most {MAX_TRAJECTORIES} [[trajectory]] tables")
    names = [t.name for t in spec.trajectory]
    for i, t in enumerate(spec.trajectory):
        p = f"trajectory[{i}]"
        _check(0 < len(t.name) <= MAX_NAME and t.name.replace("-", "").replace("_", "").isalnum()
               and t.name.isascii(), f"{p}.name", t.name,
               f"use 1 to {MAX_NAME} ASCII letters, digits, '-' and '_'")
        _check(names.count(t.name) == 1, f"{p}.name", t.name, "names must be unique")
        _check(t.kind in ("circle", "figure8"), f"{p}.kind", t.kind, "must be circle or figure8")
        _check(t.elbow in ("positive", "negative"), f"{p}.elbow", t.elbow, "must be positive or negative")
        if t.kind == "circle":
            _check(t.radius is not None, f"{p}.radius", t.radius, "a circle needs radius")
            _check(t.length is None and t.width is None, f"{p}.length", t.length, "not a circle's key")
        else:
            _check(t.length is not None, f"{p}.length", t.length, "figure8 needs length")
            _check(t.width is not None, f"{p}.width", t.width, "figure8 needs width")
            _check(t.radius is None, f"{p}.radius", t.radius, "not a figure8's key")
        _check(sim.dt <= t.tf, "simulation.dt", sim.dt, f"longer than {p}.tf = {t.tf:g}")
        _check(t.tf / sim.dt <= MAX_SAMPLES, "simulation.dt", sim.dt,
               f"{p}.tf / dt = {t.tf / sim.dt:.3g} output samples, more than {MAX_SAMPLES:.0e}")
    _check(len(sim.mass_scale) <= MAX_MASS_CASES, "simulation.mass_scale", len(sim.mass_scale),
           f"at most {MAX_MASS_CASES} mass cases")
    for i, c in enumerate(sim.controllers):
        _check(c in CONTROLLERS, f"simulation.controllers[{i}]", c,
               f"unknown controller; known: {', '.join(CONTROLLERS)}")
        _check(sim.controllers.count(c) == 1, f"simulation.controllers[{i}]", c, "listed twice")


def parse_spec(text: str, source: str = "spec") -> Spec:
    """Parse and validate TOML text; raise :class:`SpecError` on any problem."""
    if text.startswith("\ufeff"):
        raise SpecError(f"{source}: starts with a UTF-8 byte-order mark (BOM), which TOML does not allow: "
                        "save the file as UTF-8 without BOM")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source}: not valid TOML: {str(exc).splitlines()[0]}") from None
    except RecursionError:  # tomllib parses nested arrays recursively
        raise SpecError(f"{source}: not valid TOML: arrays nested too deeply") from None
    except ValueError as exc:  # tomllib lets int() refuse an integer of more than 4300 digits
        raise SpecError(f"{source}: not valid TOML: {str(exc).splitlines()[0][:80]}") from None
    return spec_from_dict(data)


def spec_from_dict(data: dict[str, Any]) -> Spec:
    """Validate plain data keyed as in TOML (e.g. :func:`spec_to_dict`'s output; None means absent)."""

    def drop_none(obj: Any) -> Any:
        if isinstance(obj, dict):
            return {k: drop_none(v) for k, v in obj.items() if v is not None}
        if isinstance(obj, list):
            return [drop_none(v) for v in obj]
        return obj

    try:
        data = drop_none(data)
    except RecursionError:
        raise SpecError("spec: nested too deeply") from None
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
            kwargs[key] = _build(globals()[f.type], key, data[key])
    spec = Spec(**kwargs)
    _validate(spec)
    return spec


def load_spec(path: str | Path | None) -> Spec:
    """Load a spec file, or the built-in default when ``path`` is None."""
    if path is None:
        return default_spec()
    from .inputs import SPEC_MAX_BYTES, InputFileError, read_text

    try:
        text = read_text(path, SPEC_MAX_BYTES)
    except InputFileError as exc:
        raise SpecError(str(exc)) from None
    return parse_spec(text, str(path))


def default_spec() -> Spec:
    """The paper's design (Table I, Table II)."""
    return parse_spec(DEFAULT_TOML, "default")


def spec_to_dict(spec: Spec) -> dict[str, Any]:
    """The spec as plain JSON-able data, keyed as in TOML (``lambda``, not ``lambda_``)."""

    def conv(obj: Any) -> Any:
        if dataclasses.is_dataclass(obj):
            return {_TOML_KEY.get(f.name, f.name): conv(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
        if isinstance(obj, tuple | list):
            return [conv(v) for v in obj]
        return obj

    return conv(spec)


def spec_sha256(spec: Spec) -> str:
    """Hash of the canonical JSON of the validated spec: equal designs hash equal whatever their layout."""
    text = json.dumps(spec_to_dict(spec), sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()
