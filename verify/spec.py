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
    "DISTURBANCES",
]

FORMULATIONS = ("paper", "separated", "product")
CONTROLLERS = ("proposed", "componentwise", "vector")
DISTURBANCES = ("none", "constant", "step", "sine", "random")


class SpecError(ValueError):
    """A spec that cannot be used; the message is one line naming the field and its value."""


def _doc(text: str, **kw: Any) -> Any:
    return field(metadata={"doc": text}, **kw)


@dataclass(frozen=True)
class Arm:
    """The planar two-link arm with point masses at the link ends (paper Fig. 1, no gravity)."""

    lengths: tuple[float, float] = _doc("L1, L2: link lengths in m, > 0.")
    masses: tuple[float, float] = _doc("Nominal M1, M2 (the paper's M̃1, M̃2) in kg, > 0.")


@dataclass(frozen=True)
class Uncertainty:
    """The uncertainty box the certificate covers (paper eq 6)."""

    mass: tuple[float, float] = _doc("c1, c2: |δm_i| ≤ c_i·M̃_i, each in [0, 1).")
    q2: tuple[float, float] = _doc("Elbow-angle range [lo, hi] in rad that the bounds cover, lo < hi.")


@dataclass(frozen=True)
class Controller:
    """The component-wise sliding-mode controller (paper eq 15-23, 26)."""

    lambda_: tuple[float, float] = _doc("λ1, λ2 > 0: sliding surfaces s = ė + λe (TOML key `lambda`).")
    eta: tuple[float, float] = _doc("η1, η2 > 0: reaching margins in s_i·ṡ_i ≤ -η_i|s_i|.")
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
    disturbance: str = _doc(
        "Torque disturbance d(t) added to u in the plant: none, constant, step, sine or random (band-limited: "
        "a multisine of 8 tones up to disturbance_frequency with seeded random phases; |d_i| ≤ amplitude_i).",
        default="none",
    )
    disturbance_amplitude: tuple[float, float] = _doc(
        "Peak |d_i| per joint in N·m, ≥ 0; within uncertainty.disturbance for the certified claims.",
        default=(0.0, 0.0),
    )
    disturbance_frequency: float = _doc("Sine frequency / random band edge in Hz, > 0.", default=1.0)
    disturbance_start: float = _doc("Time of the step in s, ≥ 0 (step only).", default=0.0)
    disturbance_seed: int = _doc("Seed of the random disturbance's phases, ≥ 0.", default=0)
    noise_q: tuple[float, float] = _doc(
        "Standard deviation of the measurement noise on q_i in rad, ≥ 0 (white Gaussian samples on the output "
        "grid, linearly interpolated between them; the controller sees q + noise).", default=(0.0, 0.0)
    )
    noise_qdot: tuple[float, float] = _doc(
        "Standard deviation of the measurement noise on q̇_i in rad/s, ≥ 0 (as noise_q).", default=(0.0, 0.0)
    )
    noise_seed: int = _doc("Seed of the measurement noise, ≥ 0.", default=0)
    chattering_cutoff: float = _doc(
        "Chattering metric: share of ∫‖u‖² above this frequency in Hz, > 0 and below the grid's Nyquist "
        "frequency 1/(2 dt).", default=10.0
    )
    initial_offset: tuple[float, float] = _doc(
        "Campaigns draw q(0) = q_ref(0) + o with |o_i| ≤ initial_offset_i in rad, ≥ 0 (the sweep uses o = 0).",
        default=(0.0, 0.0),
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


def _check(cond: bool, path: str, value: Any, why: str) -> None:
    if not cond:
        raise SpecError(f"{path} = {_fmt(value)}: {why}")


def _validate(spec: Spec) -> None:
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
    _check(sim.disturbance in DISTURBANCES, "simulation.disturbance", sim.disturbance,
           f"must be one of {', '.join(DISTURBANCES)}")
    for key in ("disturbance_amplitude", "noise_q", "noise_qdot", "initial_offset"):
        value = getattr(sim, key)
        _check(all(v >= 0 for v in value), f"simulation.{key}", list(value), "must be >= 0")
    _check(sim.disturbance_frequency > 0, "simulation.disturbance_frequency", sim.disturbance_frequency,
           "must be > 0")
    _check(sim.disturbance_start >= 0, "simulation.disturbance_start", sim.disturbance_start, "must be >= 0")
    for key in ("disturbance_seed", "noise_seed"):
        _check(getattr(sim, key) >= 0, f"simulation.{key}", getattr(sim, key), "must be >= 0")
    _check(0 < sim.chattering_cutoff < 0.5 / sim.dt, "simulation.chattering_cutoff", sim.chattering_cutoff,
           f"must be in (0, 1/(2 dt) = {0.5 / sim.dt:g}) Hz")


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
            kwargs[key] = _build(globals()[f.type], key, data[key])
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
