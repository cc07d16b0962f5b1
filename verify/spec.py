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
    "TASK_KINDS",
    "JOINT_KINDS",
    "default_trajectories",
    "Simulation",
    "Case",
    "uncertain_parameters",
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
    "GAIN_FORMULATIONS",
    "CONTROLLERS",
    "DISTURBANCES",
    "COMPILE_MODES",
]

FORMULATIONS = ("paper", "separated", "product")
#: What `controller.formulation` may name: a certificate formulation, or Table I as printed (paper's design only).
GAIN_FORMULATIONS = (*FORMULATIONS, "table1")
CONTROLLERS = ("proposed", "componentwise", "vector")
MIN_LINKS, MAX_LINKS = 2, 6  # the n-link description: 2 to 6 joints
DISTURBANCES = ("none", "constant", "step", "sine", "random")
COMPILE_MODES = ("auto", "always", "never")  # simulation.compile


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
GRAVITY = Range(0.0, 100.0, "m/s²")
MASS = Range(1e-3, 1e4, "kg")
TWO_PI = 2 * math.pi
Q2 = Range(-2 * TWO_PI, 2 * TWO_PI, "rad", text="[-4π, 4π]")
ANGLE = Q2  # a joint angle of a reference
POSITION = Range(-1e3, 1e3, "m")
AMPLITUDE = Range(0.0, 2 * TWO_PI, "rad", text="[0, 4π]")
MAX_TONES = 8  # tones per joint of a sines reference
GAIN = Range(1e-6, 1e9, "N·m")
MAX_SAMPLES = 10**6  # output samples per run, tf / dt (the dt doc says 10^6)
MAX_MASS_CASES = 100
MAX_VERTEX_CASES = 64  # simulation.vertices: at most 2^6 box vertices
MAX_TRAJECTORIES = 20
MAX_NAME = 64


@dataclass(frozen=True)
class Link:
    """One rigid link of the planar chain, base side at its joint, tip side at the next joint (or the tip)."""

    length: float = _doc("L_i: joint-to-joint length in m.", LENGTH)
    mass: float = _doc("m_i: nominal mass in kg.", MASS)
    com: float | None = _doc(
        "r_i: centre of mass from the joint along the link in m, in [0, L_i]; default L_i (a point mass at the "
        "link's end, as in the paper).", Range(0.0, 1e3, "m"), default=None)
    inertia: float = _doc("I_i: rotational inertia about the centre of mass in kg·m², at most m_i·L_i².",
                          Range(0.0, 1e10, "kg·m²"), default=0.0)
    viscous: float = _doc("b_i: viscous friction of the joint in N·m·s/rad.", Range(0.0, 1e3, "N·m·s/rad"),
                          default=0.0)
    coulomb: float = _doc("f_i: Coulomb friction of the joint in N·m.", Range(0.0, 1e3, "N·m"), default=0.0)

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

    mass: float = _doc("m_p: nominal payload mass in kg.", Range(0.0, 1e3, "kg"), default=0.0)


@dataclass(frozen=True, init=False)
class Arm:
    """The planar serial arm: 2 to 6 revolute joints with parallel axes, base to tip.

    Two layouts describe it: the paper's ``[arm] lengths, masses`` (point masses at the link ends, paper Fig. 1)
    and one ``[[arm.link]]`` table per link. ``Arm(lengths=..., masses=...)`` builds the first;
    :attr:`lengths` and :attr:`masses` are views for either.
    """

    links: tuple[Link, ...] = _doc("The links, base to tip (TOML [[arm.link]]; or [arm] lengths and masses).")
    gravity: float = _doc("g in m/s² along −y of the base frame; 0 (default) = horizontal plane.", GRAVITY,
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

    mass: tuple[float, ...] = _doc("c_i: |δm_i| ≤ c_i·m_i per link.", Range(0.0, 1.0, hi_open=True))
    q: tuple[tuple[float, float], ...] = _doc(
        "Ranges [lo, hi] in rad of the relative angles q2..qn (n − 1 pairs, lo < hi, hi − lo ≤ 2π: one period is "
        "every angle) that the bounds cover; `q2 = [lo, hi]` for n = 2.", Q2)
    inertia: tuple[float, ...] = _doc("|δI_i| ≤ c·I_i per link; default 0.", Range(0.0, 1.0, hi_open=True),
                                      default=())
    payload: float = _doc("|δm_p| ≤ c·m_p; default 0.", Range(0.0, 1.0), default=0.0)
    friction: tuple[float, ...] = _doc(
        "Per joint, |δb_i| ≤ c·b_i and |δf_i| ≤ c·f_i; default 0.", Range(0.0, 1.0), default=())
    disturbance: tuple[float, ...] = _doc(
        "Per joint, |d_i(t)| ≤ this for any disturbance signal; default 0.", Range(0.0, 1e4, "N·m"), default=())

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

    lambda_: tuple[float, ...] = _doc("λ_i, one per joint: sliding surfaces s = ė + λe (TOML key `lambda`).",
                                      Range(1e-3, 1e4, "1/s"))
    eta: tuple[float, ...] = _doc("η_i, one per joint: reaching margins in s_i·ṡ_i ≤ -η_i|s_i|.",
                                  Range(1e-9, 1e6, "rad/s²"))
    tanh_slope: float = _doc("Slope of the smoothed switching law V = -K∘tanh(slope·s).", Range(1.0, 1e6, "s/rad"))
    boundary_layer: float | None = _doc(
        "δ: reaching is guaranteed only where |s_i| ≥ δ; default 3/tanh_slope.", Range(1e-9, 1e3, "rad/s"),
        default=None
    )
    formulation: str | None = _doc(
        "Gains the `proposed` controller uses. Default: those of the formulation that decided the verdict (none "
        "when the design is not certified: then only the baselines run). Or one of paper, separated, product, and "
        "table1 (the paper's design exactly as printed: ΔG and |M⁻¹| of Table I, Mo at q2 = π/2; no guarantee).",
        default=None,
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
    """A reference: in task space, the end effector in world coordinates (paper eq 24, 25; Table II), or in joint
    space, the joint angles themselves (any number of joints).

    Task space (``kind`` circle or figure8) needs ``center``, ``start`` and the shape; the joint angles follow by an
    inverse kinematics that is well posed for the arm: eq (2) for n = 2; for n ≥ 3 the end-effector orientation
    θ_n = q_1 + … + q_n is held at ``orientation`` and, for n ≥ 4, q_4..q_n at ``hold``, which leaves the wrist
    point (joint 3) to eq (2) with L_1, L_2. Joint space: ``quintic`` moves every joint from ``q_start`` to
    ``q_end`` by the minimum-jerk profile 10s³ − 15s⁴ + 6s⁵ (s = t/t_f; at rest at both ends); ``sines`` is
    r_i(t) = offset_i + Σ_k amplitude_ik sin(2π frequency_ik t + phase_ik) per joint.
    """

    name: str = _doc(f"Name of the run, used in file names: letters, digits, '-' and '_', at most {MAX_NAME} "
                     "characters.")
    kind: str = _doc("Task space: circle (eq 24) or figure8 (eq 25); joint space: quintic or sines.")
    tf: float = _doc("Duration t_f in s.", Range(1e-2, 1e4, "s"))
    center: tuple[float, float] | None = _doc("(x_dc, y_dc) in m (task space).", POSITION, default=None)
    start: tuple[float, float] | None = _doc(
        "Initial end-effector position (x0, y0) in m (task space); the arm starts at rest.", POSITION, default=None)
    radius: float | None = _doc("r_d in m (circle only).", LENGTH, default=None)
    length: float | None = _doc("l_d in m (figure8 only).", LENGTH, default=None)
    width: float | None = _doc("w_d in m (figure8 only).", LENGTH, default=None)
    elbow: str = _doc("Inverse-kinematics branch: positive (q2 in (0, π), the default) or negative.",
                      default="positive")
    orientation: float | None = _doc(
        "Task space, n ≥ 3 (required there): end-effector orientation q_1 + … + q_n held along the path, in rad.",
        ANGLE, default=None)
    hold: tuple[float, ...] | None = _doc(
        "Task space, n ≥ 4 (required there): q_4..q_n held at these n − 3 values, in rad.", ANGLE, default=None)
    q_start: tuple[float, ...] | None = _doc("quintic: joint angles at t = 0, one per joint, in rad; the arm "
                                             "starts at rest there.", ANGLE, default=None)
    q_end: tuple[float, ...] | None = _doc("quintic: joint angles at t = t_f, one per joint, in rad.", ANGLE,
                                           default=None)
    offset: tuple[float, ...] | None = _doc("sines: offset_i, one per joint, in rad.", ANGLE, default=None)
    amplitude: tuple[tuple[float, ...], ...] | None = _doc(
        f"sines: per joint, the amplitudes of its 1 to {MAX_TONES} tones in rad (a list per joint).", AMPLITUDE,
        default=None)
    frequency: tuple[tuple[float, ...], ...] | None = _doc(
        "sines: per joint, the frequency of each tone in Hz, below the output grid's Nyquist frequency 1/(2 dt).",
        Range(1e-3, 1e3, "Hz"), default=None)
    phase: tuple[tuple[float, ...], ...] | None = _doc(
        "sines: per joint, the phase of each tone in rad; default 0. The arm starts at rest at r(0).", ANGLE,
        default=None)


#: Trajectory keys written out even at None (the layout, and hash, of a task-space design before joint space).
_TRAJECTORY_KEPT_NONE = ("radius", "length", "width")
TASK_KINDS, JOINT_KINDS = ("circle", "figure8"), ("quintic", "sines")


CASE_OFFSET = Range(-0.99, 10.0)  # relative offsets of a named case: a mass or inertia stays > 0
FRICTION_OFFSET = Range(-1.0, 10.0)  # friction may drop to 0
PER_JOINT_SIM = ("disturbance_amplitude", "noise_q", "noise_qdot", "initial_offset")


@dataclass(frozen=True)
class Case:
    """A named parameter point of the closed-loop runs (TOML ``[[simulation.case]]``), relative to nominal.

    Each entry is a relative offset: the true value is nominal·(1 + offset); an omitted one is 0 (nominal).
    """

    name: str = _doc(f"Name of the case, used in run names: letters, digits, '-' and '_', at most {MAX_NAME} "
                     "characters.")
    mass: tuple[float, ...] = _doc("δm_i/m_i per link.", CASE_OFFSET, default=())
    inertia: tuple[float, ...] = _doc("δI_i/I_i per link.", CASE_OFFSET, default=())
    payload: float = _doc("δm_p/m_p.", CASE_OFFSET, default=0.0)
    friction: tuple[float, ...] = _doc("δb_i/b_i and δf_i/f_i per joint (both by the same factor).",
                                       FRICTION_OFFSET, default=())


@dataclass(frozen=True)
class Simulation:
    """The closed-loop runs (paper Section IV)."""

    mass_scale: tuple[float, ...] = _doc(
        f"True masses M_i·(1 + s) for each s listed (at most {MAX_MASS_CASES}): the paper's three cases. Used for "
        "an arm of the paper's class (two point masses, masses the only uncertainty) when no [[simulation.case]] "
        "is given.", Range(-0.99, 10.0), default=(0.0, 0.27, -0.27)
    )
    cases: tuple[Case, ...] = _doc(
        f"Named parameter points (TOML [[simulation.case]], at most {MAX_MASS_CASES}); default: mass_scale for an "
        "arm of the paper's class, else nominal, low (every uncertain parameter at the low end of its box) and "
        "high (every one at the high end).", default=()
    )
    vertices: bool = _doc(
        f"Also run every vertex of the parameter box (each uncertain parameter at the low or high end), named "
        f"vtx-<l|h per parameter>; refused when the box has more than {MAX_VERTEX_CASES} vertices (then name the "
        "points as [[simulation.case]]).", default=False
    )
    controllers: tuple[str, ...] = _doc("Controllers to run: proposed, componentwise, vector.",
                                        default=CONTROLLERS)
    rtol: float = _doc("CVODES relative tolerance.", Range(1e-14, 0.1), default=1e-8)
    atol: float = _doc("CVODES absolute tolerance.", Range(1e-14, 1.0), default=1e-8)
    dt: float = _doc("Output grid step in s; at most t_f and at least t_f / 10^6 (samples per run).",
               Range(1e-6, 1e3, "s"), default=1e-3)
    coulomb_smoothing: float = _doc(
        "v_s: the plant's and the controller's Coulomb friction f_i·sign(q̇_i) is simulated as f_i·tanh(q̇_i/v_s) "
        "in rad/s (a discontinuous right-hand side would stall the integrator).", Range(1e-6, 1.0, "rad/s"),
        default=1e-2
    )
    componentwise_gain: tuple[float, ...] | None = _doc(
        "U_i of the relay baseline in N·m, one per joint; default: sized by its existence condition.", GAIN,
        default=None
    )
    vector_gain: float | None = _doc(
        "U0 of the unit-vector baseline in N·m; default: sized by its existence condition.", GAIN, default=None
    )
    disturbance: str = _doc(
        "Torque disturbance d(t) added to u in the plant: none, constant, step, sine or random (band-limited: "
        "a multisine of 8 tones up to disturbance_frequency with seeded random phases; |d_i| ≤ amplitude_i).",
        default="none",
    )
    disturbance_amplitude: tuple[float, ...] = _doc(
        "Peak |d_i| per joint in N·m (one per joint, default 0); within uncertainty.disturbance for the certified "
        "claims.", Range(0.0, 1e4, "N·m"), default=(),
    )
    disturbance_frequency: float = _doc("Sine frequency / random band edge in Hz.", Range(1e-3, 1e4, "Hz"),
                                        default=1.0)
    disturbance_start: float = _doc("Time of the step in s (step only).", Range(0.0, 1e4, "s"), default=0.0)
    disturbance_seed: int = _doc("Seed of the random disturbance's phases.", Range(0, 2**32 - 1, text="[0, 2^32 - 1]"),
                                 default=0)
    noise_q: tuple[float, ...] = _doc(
        "Standard deviation of the measurement noise on q_i in rad, one per joint, default 0 (white Gaussian "
        "samples on the output grid, linearly interpolated between them; the controller sees q + noise).",
        Range(0.0, 1.0, "rad"), default=()
    )
    noise_qdot: tuple[float, ...] = _doc(
        "Standard deviation of the measurement noise on q̇_i in rad/s (as noise_q).", Range(0.0, 100.0, "rad/s"),
        default=()
    )
    noise_seed: int = _doc("Seed of the measurement noise.", Range(0, 2**32 - 1, text="[0, 2^32 - 1]"), default=0)
    chattering_cutoff: float = _doc(
        "Chattering metric: share of ∫‖u‖² above this frequency in Hz, below the grid's Nyquist "
        "frequency 1/(2 dt).", Range(1e-3, 1e6, "Hz"), default=10.0
    )
    initial_offset: tuple[float, ...] = _doc(
        "Campaigns draw q(0) = q_ref(0) + o with |o_i| ≤ initial_offset_i in rad, one per joint, default 0 (the "
        "sweep uses o = 0).", Range(0.0, math.pi, "rad", text="[0, π]"), default=(),
    )
    compile: str = _doc(
        "Compile the closed loop's functions to C with the system compiler (gcc, when found), kept in a cache on "
        "disk ($SMC_VERIFY_CACHE, else ~/.cache/smc-verify) for the next run: auto (only where it pays: campaigns "
        "of at least 200 runs; the few runs per loop of python -m sim cost less than compiling), always (every "
        "loop) or never (CasADi's virtual machine only). The values are the same either way (sim.compiled); the "
        "spec's hash does not depend on it.", default="auto",
    )


def _paper_trajectories() -> tuple[Trajectory, ...]:
    """Table II's references, read from :data:`DEFAULT_TOML` so that the paper's values stand in one place."""
    tables = tomllib.loads(DEFAULT_TOML)["trajectory"]
    return tuple(_build(Trajectory, f"trajectory[{i}]", t) for i, t in enumerate(tables))


DEFAULT_SWING = 0.5  # rad: the default reference's largest amplitude per joint


def default_trajectories(arm: Arm, uncertainty: Uncertainty) -> tuple[Trajectory, ...]:
    """The references of a spec without [[trajectory]].

    Table II's two for the paper's geometry (two links of 1 m, the arm they are written for); for any other arm one
    joint-space ``sines`` reference inside the certified q ranges: r_i = offset_i + a_i cos(2π·0.2 Hz·t) over
    5 s (one period, from rest), with q_1 about 0 (no range: the bounds cover every q_1) at a_1 = 0.5 rad and
    q_k, k ≥ 2, about the middle of its range with a_k = min(0.5 rad, a quarter of the range's width), so that
    r_k stays in the middle half of the range.
    """
    if arm.n == 2 and arm.lengths == (1.0, 1.0):
        return _paper_trajectories()
    offset = (0.0, *(0.5 * (lo + hi) for lo, hi in uncertainty.q))
    swing = (DEFAULT_SWING, *(min(DEFAULT_SWING, 0.25 * (hi - lo)) for lo, hi in uncertainty.q))
    n = arm.n
    return (Trajectory(name="joint-sines", kind="sines", tf=5.0, offset=offset,
                       amplitude=tuple((a,) for a in swing), frequency=((0.2,),) * n,
                       phase=((0.5 * math.pi,),) * n),)


@dataclass(frozen=True)
class Spec:
    """A whole design: arm, uncertainty, controller, bound settings, references and simulation."""

    arm: Arm = _doc("The arm.")
    uncertainty: Uncertainty = _doc("The uncertainty box.")
    controller: Controller = _doc("The controller.")
    bounds: BoundSettings = _doc("Bound settings.", default_factory=BoundSettings)
    trajectory: tuple[Trajectory, ...] = _doc(
        "References (TOML [[trajectory]]); default: :func:`default_trajectories` (the paper's two for its arm).",
        default=())
    simulation: Simulation = _doc("Simulation settings.", default_factory=Simulation)

    def __post_init__(self) -> None:
        # an omitted per-link uncertainty is 0 for every link: stored filled, so that equal designs compare equal
        unc, n = self.uncertainty, self.arm.n
        fill = {k: (0.0,) * n for k in ("inertia", "friction", "disturbance") if getattr(unc, k) == ()}
        if fill:
            object.__setattr__(self, "uncertainty", dataclasses.replace(unc, **fill))
        # per-joint simulation settings and case offsets likewise (so the paper's design keeps its hash)
        sim = self.simulation
        # (the two-link default (0, 0) too: a design built from the paper's by replacing the arm keeps the default)
        fill = {k: (0.0,) * n for k in PER_JOINT_SIM
                if getattr(sim, k) in ((), (0.0, 0.0)) and len(getattr(sim, k)) != n}
        cases = tuple(dataclasses.replace(c, **{k: (0.0,) * n for k in ("mass", "inertia", "friction")
                                                 if getattr(c, k) == ()}) for c in sim.cases)
        if fill or cases != sim.cases:
            object.__setattr__(self, "simulation", dataclasses.replace(sim, cases=cases, **fill))
        if not self.trajectory:  # stored filled too: the references run are the ones the spec (and hash) shows
            object.__setattr__(self, "trajectory", default_trajectories(self.arm, self.uncertainty))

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
# formulation = "product" # gains of `proposed`; default: the formulation that decided the verdict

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

_TOML_KEY = {"lambda_": "lambda", "cases": "case"}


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
    if base == "bool":
        if not isinstance(value, bool):
            raise SpecError(f"{path} = {_fmt(value)}: expected true or false")
        return value
    if base == "str":
        if not isinstance(value, str):
            raise SpecError(f"{path} = {_fmt(value)}: expected a string")
        return value
    if base == "tuple[float, float]":
        return _numbers(path, value, 2, sane)
    if base == "tuple[float, ...]":
        return _numbers(path, value, None, sane)
    if base == "tuple[tuple[float, float], ...]":
        if not isinstance(value, list) or not value:
            raise SpecError(f"{path} = {_fmt(value)}: expected a non-empty list of [lo, hi] pairs")
        return tuple(_numbers(f"{path}[{i}]", r, 2, sane) for i, r in enumerate(value))
    if base == "tuple[tuple[float, ...], ...]":
        if not isinstance(value, list) or not value:
            raise SpecError(f"{path} = {_fmt(value)}: expected a non-empty list of lists of numbers")
        return tuple(_numbers(f"{path}[{i}]", r, None, sane) for i, r in enumerate(value))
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


def _build_arm(table: Any) -> Arm:
    """[arm]: the paper's ``lengths, masses`` or one [[arm.link]] table per link, plus gravity and payload."""
    if not isinstance(table, dict):
        raise SpecError(f"arm = {_fmt(table)}: expected a table")
    for key in table:
        if key not in ("lengths", "masses", "link", "gravity", "payload"):
            raise SpecError(f"arm.{key} = {_fmt(table[key])}: unknown key")
    extra: dict[str, Any] = {}
    if "gravity" in table:
        extra["gravity"] = _in_range("arm.gravity", _number("arm.gravity", table["gravity"]), GRAVITY)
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
        return Arm(links, **extra)
    values = {}
    for key in ("lengths", "masses"):
        if key not in table:
            raise SpecError(f"arm.{key}: missing (required: {key} of the links, or [[arm.link]] tables)")
        values[key] = _convert(f"arm.{key}", "tuple[float, ...]", table[key], LENGTH if key == "lengths" else MASS)
        _check(MIN_LINKS <= len(values[key]) <= MAX_LINKS, f"arm.{key}", list(values[key]), f"{count} numbers")
    return Arm(lengths=values["lengths"], masses=values["masses"], **extra)


def _build_simulation(table: Any) -> Simulation:
    """[simulation], with its [[simulation.case]] tables."""
    if not isinstance(table, dict):
        raise SpecError(f"simulation = {_fmt(table)}: expected a table")
    items = table.get("case", [])
    if not isinstance(items, list) or ("case" in table and not items):
        raise SpecError(f"simulation.case = {_fmt(items)}: expected one or more [[simulation.case]] tables")
    cases = tuple(_build(Case, f"simulation.case[{i}]", t) for i, t in enumerate(items))
    sim = _build(Simulation, "simulation", {k: v for k, v in table.items() if k != "case"})
    return dataclasses.replace(sim, cases=cases)


def one_period(lo: float, hi: float) -> tuple[float, float]:
    """[lo, hi], or [lo, lo + 2π] when the range is wider than one period: the same set of angles (M, N and g are
    2π-periodic in each angle), and a range that branch and bound can split. The upper end is rounded up two ulps so
    that the real width is at least 2π (the float 2π is below the real one)."""
    if hi - lo <= TWO_PI:
        return lo, hi
    return lo, min(hi, math.nextafter(math.nextafter(lo + TWO_PI, math.inf), math.inf))


def _build_uncertainty(table: Any) -> Uncertainty:
    """[uncertainty], with ``q2 = [lo, hi]`` accepted for ``q = [[lo, hi]]``; ranges wider than 2π are one period."""
    if isinstance(table, dict) and "q2" in table:
        if "q" in table:
            raise SpecError(f"uncertainty.q2 = {_fmt(table['q2'])}: give q2 or q, not both")
        q2 = _convert("uncertainty.q2", "tuple[float, float]", table["q2"], Q2)
        table = {**{k: v for k, v in table.items() if k != "q2"}, "q": [list(q2)]}
    unc = _build(Uncertainty, "uncertainty", table)
    return dataclasses.replace(unc, q=tuple(one_period(lo, hi) for lo, hi in unc.q), q2=None)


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
    sim = spec.simulation
    for key in PER_JOINT_SIM:
        _check(len(getattr(sim, key)) == n, f"simulation.{key}", list(getattr(sim, key)),
               f"expected {n} values, one per joint")
    if sim.componentwise_gain is not None:
        _check(len(sim.componentwise_gain) == n, "simulation.componentwise_gain", list(sim.componentwise_gain),
               f"expected {n} values, one per joint")
    for i, c in enumerate(sim.cases):
        for key in ("mass", "inertia", "friction"):
            _check(len(getattr(c, key)) == n, f"simulation.case[{i}].{key}", list(getattr(c, key)),
                   f"expected {n} values, one per link")
    _check(len(unc.q) == n - 1, "uncertainty.q", [list(r) for r in unc.q],
           f"expected {n - 1} ranges [lo, hi], of q2..q{n}")


def _validate_chain(spec: Spec) -> None:
    """Cross-field checks of the n-link description (each number's own range was checked when it was read)."""
    for i, k in enumerate(spec.arm.links):
        p = f"arm.link[{i}]"
        _check(0 <= k.r <= k.length, f"{p}.com", k.r, f"must be in [0, length = {k.length:g}] m")
        _check(0 <= k.inertia <= k.mass * k.length**2, f"{p}.inertia", k.inertia,
               f"must be in [0, mass·length² = {k.mass * k.length**2:g}] kg·m²")
        # M(q) is positive definite for every q iff each link's angular rate shows in its kinetic energy
        _check(k.mass * k.r**2 + k.inertia > 0, f"{p}.com", k.r, "with inertia 0 the centre of mass must be > 0 "
               "(else M(q) is singular)")


def uncertain_parameters(spec: Spec) -> list[int]:
    """Indices, in the offset layout (mass (n), inertia (n), payload, friction (n)) of a simulation case, of the
    parameters the box lets vary: relative uncertainty > 0 and a nominal value that is not 0."""
    arm, unc = spec.arm, spec.uncertainty
    nominal = [*arm.masses, *(k.inertia for k in arm.links), arm.payload.mass,
               *(max(k.viscous, k.coulomb) for k in arm.links)]
    rel = [*unc.mass, *unc.inertia, unc.payload, *unc.friction]
    return [k for k, (v, c) in enumerate(zip(nominal, rel)) if v != 0 and c > 0]


def _is_name(name: str) -> bool:
    """A name usable in file names: 1 to MAX_NAME ASCII letters, digits, '-' and '_'."""
    return 0 < len(name) <= MAX_NAME and name.replace("-", "").replace("_", "").isalnum() and name.isascii()


def _validate_trajectory(p: str, t: Trajectory, n: int, dt: float) -> None:
    """The keys a reference of its kind needs (and no others), one value per joint, tones below Nyquist."""
    kinds = (*TASK_KINDS, *JOINT_KINDS)
    _check(t.kind in kinds, f"{p}.kind", t.kind, f"must be one of {', '.join(kinds)}")
    task = t.kind in TASK_KINDS
    keys = {"circle": ("center", "start", "radius", "orientation", "hold"),
            "figure8": ("center", "start", "length", "width", "orientation", "hold"),
            "quintic": ("q_start", "q_end"), "sines": ("offset", "amplitude", "frequency", "phase")}[t.kind]
    optional = {"center", "start", "radius", "length", "width", "orientation", "hold", "q_start", "q_end",
                "offset", "amplitude", "frequency", "phase"}
    for key in sorted(optional - set(keys)):
        _check(getattr(t, key) is None, f"{p}.{key}", getattr(t, key), f"not a key of a {t.kind} reference")
    _check(task or t.elbow == "positive", f"{p}.elbow", t.elbow, "a joint-space reference has no elbow branch")
    _check(t.elbow in ("positive", "negative"), f"{p}.elbow", t.elbow, "must be positive or negative")
    if task:
        needs = {"center", "start", *keys[2:-2]} | ({"orientation"} if n >= 3 else set()) \
            | ({"hold"} if n >= 4 else set())
        why = {"orientation": f"a task-space reference of {n} links holds the end-effector orientation "
                              "q1 + … + qn: give it in rad",
               "hold": f"a task-space reference of {n} links holds q4..q{n}: give hold = {n - 3} angles in rad"}
        for key in sorted(needs):
            _check(getattr(t, key) is not None, f"{p}.{key}", None, why.get(key, f"a {t.kind} needs {key}"))
        _check(n >= 3 or t.orientation is None, f"{p}.orientation", t.orientation,
               "with 2 links the position fixes the orientation: remove it")
        _check(n >= 4 or t.hold is None, f"{p}.hold", t.hold and list(t.hold), f"no joints beyond q3 with {n} links")
        if t.hold is not None:
            _check(len(t.hold) == n - 3, f"{p}.hold", list(t.hold), f"expected {n - 3} values, q4..q{n}")
        return
    for key in keys:
        if key == "phase" and t.phase is None:
            continue
        v = getattr(t, key)
        _check(v is not None, f"{p}.{key}", v, f"a {t.kind} reference needs {key}, one per joint")
        _check(len(v) == n, f"{p}.{key}", _plain(v), f"expected {n} entries, one per joint")
    if t.kind == "sines":
        for i in range(n):
            tones = len(t.amplitude[i])
            _check(tones <= MAX_TONES, f"{p}.amplitude[{i}]", list(t.amplitude[i]), f"at most {MAX_TONES} tones")
            for key in ("frequency", "phase"):
                v = getattr(t, key)
                if v is not None:
                    _check(len(v[i]) == tones, f"{p}.{key}[{i}]", list(v[i]),
                           f"expected {tones} values, one per amplitude of joint {i + 1}")
            for k, f in enumerate(t.frequency[i]):
                _check(f < 0.5 / dt, f"{p}.frequency[{i}][{k}]", f,
                       f"at or above the output grid's Nyquist frequency 1/(2 dt) = {0.5 / dt:g} Hz")


def _plain(value: Any) -> Any:
    """Tuples (nested) as lists, for an error message that reads like the spec."""
    return [_plain(v) for v in value] if isinstance(value, tuple) else value


def _validate(spec: Spec) -> None:
    """The checks that involve more than one number; each number's own range was checked by :func:`_build`."""
    _validate_counts(spec)
    unc, ctl, sim = spec.uncertainty, spec.controller, spec.simulation
    for k, (lo, hi) in enumerate(unc.q):
        path = "uncertainty.q2" if k == 0 else f"uncertainty.q[{k}]"
        _check(lo < hi, path, [lo, hi], f"range of q{k + 2} must be non-empty: lo < hi")
    _check(ctl.formulation is None or ctl.formulation in GAIN_FORMULATIONS, "controller.formulation",
           ctl.formulation, f"must be one of {', '.join(GAIN_FORMULATIONS)} (or absent: the verdict's)")
    _check(len(spec.trajectory) <= MAX_TRAJECTORIES, "trajectory", len(spec.trajectory),
           f"at most {MAX_TRAJECTORIES} [[trajectory]] tables")
    names = [t.name for t in spec.trajectory]
    for i, t in enumerate(spec.trajectory):
        p = f"trajectory[{i}]"
        _check(_is_name(t.name), f"{p}.name", t.name,
               f"use 1 to {MAX_NAME} ASCII letters, digits, '-' and '_'")
        _check(names.count(t.name) == 1, f"{p}.name", t.name, "names must be unique")
        _validate_trajectory(p, t, spec.arm.n, sim.dt)
        _check(sim.dt <= t.tf, "simulation.dt", sim.dt, f"longer than {p}.tf = {t.tf:g}")
        _check(t.tf / sim.dt <= MAX_SAMPLES, "simulation.dt", sim.dt,
               f"{p}.tf / dt = {t.tf / sim.dt:.3g} output samples, more than {MAX_SAMPLES:.0e}")
    _check(len(sim.cases) <= MAX_MASS_CASES, "simulation.case", len(sim.cases),
           f"at most {MAX_MASS_CASES} [[simulation.case]] tables")
    case_names = [c.name for c in sim.cases]
    for i, c in enumerate(sim.cases):
        _check(_is_name(c.name), f"simulation.case[{i}].name", c.name,
               f"use 1 to {MAX_NAME} ASCII letters, digits, '-' and '_'")
        _check(case_names.index(c.name) == i, f"simulation.case[{i}].name", c.name,
               f"names must be unique (also simulation.case[{case_names.index(c.name)}])")
    if sim.vertices:
        p = uncertain_parameters(spec)
        _check(2 ** len(p) <= MAX_VERTEX_CASES, "simulation.vertices", True,
               f"the box has 2^{len(p)} vertices ({len(p)} uncertain parameters), more than {MAX_VERTEX_CASES}: name "
               "the points to run as [[simulation.case]] tables")
    _check(len(sim.mass_scale) <= MAX_MASS_CASES, "simulation.mass_scale", len(sim.mass_scale),
           f"at most {MAX_MASS_CASES} mass cases")
    for i, c in enumerate(sim.controllers):
        _check(c in CONTROLLERS, f"simulation.controllers[{i}]", c,
               f"unknown controller; known: {', '.join(CONTROLLERS)}")
        _check(sim.controllers.count(c) == 1, f"simulation.controllers[{i}]", c, "listed twice")
    _validate_chain(spec)
    # campaign settings: each number's own range is checked where it is read; here the name and what involves two
    _check(sim.disturbance in DISTURBANCES, "simulation.disturbance", sim.disturbance,
           f"must be one of {', '.join(DISTURBANCES)}")
    _check(sim.compile in COMPILE_MODES, "simulation.compile", sim.compile,
           f"must be one of {', '.join(COMPILE_MODES)}")
    _check(0 < sim.chattering_cutoff < 0.5 / sim.dt, "simulation.chattering_cutoff", sim.chattering_cutoff,
           f"must be in (0, 1/(2 dt) = {0.5 / sim.dt:g}) Hz")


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
            build = {"arm": _build_arm, "uncertainty": _build_uncertainty,
                     "simulation": _build_simulation}.get(key)
            kwargs[key] = build(data[key]) if build else _build(globals()[f.type], key, data[key])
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
        if isinstance(obj, Arm | Uncertainty):
            return _compact(obj, conv)
        if isinstance(obj, Simulation):  # settings added later are written only when set: designs keep their hash
            out = {_TOML_KEY.get(f.name, f.name): conv(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
            for f in dataclasses.fields(obj):
                if f.name in _LATER and getattr(obj, f.name) == (f.default if f.default is not dataclasses.MISSING
                                                                 else f.default_factory()):
                    out.pop(_TOML_KEY.get(f.name, f.name))
            return out
        if isinstance(obj, Trajectory):  # keys of the other kinds left out (a task-space design hashes as before)
            return {f.name: conv(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                    if getattr(obj, f.name) is not None or f.name in _TRAJECTORY_KEPT_NONE}
        if dataclasses.is_dataclass(obj):
            return {_TOML_KEY.get(f.name, f.name): conv(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
        if isinstance(obj, tuple | list):
            return [conv(v) for v in obj]
        return obj

    return conv(spec)


_LATER = ("cases", "coulomb_smoothing", "vertices", "compile")  # Simulation fields added after designs were hashed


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
    data = spec_to_dict(spec)
    data["simulation"].pop("compile", None)  # how runs are evaluated, not the design (the values are the same)
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()
