"""``python -m verify.urdf ARM.urdf [--gravity G] > arm.toml``: a planar serial chain from a URDF, as a spec.

The URDF (read with yourdfpy) must be one serial chain of 2 to 6 revolute (or continuous) joints whose axes are
parallel and point the same way. Fixed joints are merged: links before the first moving joint are the base (they do
not move, their inertia plays no part), links after a moving joint, through fixed joints, are one rigid body with
it. What the spec cannot describe is refused with one line naming the joint or link, exit 2, nothing printed:
prismatic, floating or planar joints, branching, non-parallel axes, a centre of mass off the line between a link's
joints, a last link without a tip frame.

Conversion (at the zero configuration of the URDF):

* the plane is normal to the joint axis a; link i runs from joint i to joint i+1 (the last one to the tip: the
  origin of the last link reached through fixed joints), L_i the length of that step projected on the plane;
* mass, centre of mass (its distance r_i along the link) and I_i = aᵀ R I Rᵀ a about the centre of mass, merged
  over the rigid body by the parallel-axis theorem; damping and friction of ``<dynamics>`` give b_i, f_i;
* gravity (``--gravity``, default 9.81 along −z of the URDF base, the ROS convention) projected on the plane;
  −y of the spec's base frame is its direction there (with no in-plane part the plane is horizontal: 0);
* the spec's q_i (i ≥ 2) are the URDF's plus the bend between links i−1 and i at zero, so the joint limits,
  shifted by that bend, give the ranges of ``[uncertainty] q`` (continuous joints: [−π, π]).

Numbers of the arm are written to 12 significant digits, the ranges of q exactly (a range must not shrink).
The uncertainty and controller sections written are starting values for the user to review; the optional ones
are written commented out.
"""

from __future__ import annotations

import contextlib
import io
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

import numpy as np

from .spec import MAX_LINKS, MIN_LINKS, Arm, Link, Payload, SpecError, parse_spec

__all__ = ["UrdfError", "Chain", "read_chain", "spec_text", "main"]

ROS_GRAVITY = 9.81
_TOL = 1e-9  # relative tolerance of "parallel" and "on the line": URDF numbers are decimal, printed to ~6-12 digits


class UrdfError(ValueError):
    """A URDF that is not a planar serial chain the spec can describe; one line naming the joint or link."""


@dataclass(frozen=True)
class Chain:
    """What a URDF gives: the arm, the ranges of q2..qn in the spec's convention and the joint names."""

    arm: Arm
    q: tuple[tuple[float, float], ...]
    joints: tuple[str, ...]
    offsets: tuple[float, ...]  # spec q_i − URDF q_i at each joint (the bend of link i from link i−1 at zero)


def _round(x: float) -> float:
    return float(f"{x:.12g}") + 0.0  # + 0.0: no -0.0 in the spec


def _origin(T) -> np.ndarray:
    return np.eye(4) if T is None else np.asarray(T, dtype=float)


def _dyn(joint, key: str) -> float:
    d = joint.dynamics
    value = getattr(d, key, None) if d is not None else None
    return 0.0 if value is None else float(value)


def _load(path: Path):
    import yourdfpy

    try:
        text = path.read_bytes()
    except OSError as exc:
        raise UrdfError(f"{path}: cannot read: {exc.strerror}") from None
    try:  # the XML first, for a message that says where it breaks
        ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        raise UrdfError(f"{path}: not well-formed XML: {exc}") from None
    sink = io.StringIO()
    try:  # yourdfpy prints its parse attempts; the user sees one line only
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            urdf = yourdfpy.URDF.load(io.BytesIO(text), build_scene_graph=False, load_meshes=False,
                                      build_collision_scene_graph=False, load_collision_meshes=False)
    except Exception as exc:  # any parser failure is the input's fault: one line
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise UrdfError(f"{path}: not a readable URDF: {first}") from None
    if urdf.robot is None:
        raise UrdfError(f"{path}: not a readable URDF")
    return urdf.robot


def _serial(robot) -> list:
    """The joints from the root link to the tip; branching refused."""
    children = {}
    for j in robot.joints:
        if j.parent in children:
            raise UrdfError(f"joint {j.name}: branching at link {j.parent} (also joint {children[j.parent].name}); "
                            "only a serial chain is supported")
        children[j.parent] = j
    child_links = {j.child for j in robot.joints}
    roots = [link.name for link in robot.links if link.name not in child_links]
    if len(roots) != 1:
        raise UrdfError(f"link {roots[1] if roots else robot.links[0].name}: expected one root link, found "
                        f"{len(roots)}")
    chain, link = [], roots[0]
    while link in children:
        chain.append(children[link])
        link = children[link].child
    if len(chain) != len(robot.joints):
        stray = next(j for j in robot.joints if j not in chain)
        raise UrdfError(f"joint {stray.name}: not on the chain from the root link {roots[0]}")
    return chain


def _body_inertia(links, frames, axis):
    """Mass, centre of mass (base frame) and inertia about the axis through it, of rigidly joined links."""
    parts = []
    for link, T in zip(links, frames):
        inertial = link.inertial
        if inertial is None or not inertial.mass:
            continue
        Ti = T @ _origin(inertial.origin)
        R = Ti[:3, :3]
        I = np.zeros((3, 3)) if inertial.inertia is None else np.asarray(inertial.inertia, dtype=float)
        parts.append((float(inertial.mass), Ti[:3, 3], float(axis @ R @ I @ R.T @ axis)))
    mass = sum(m for m, _, _ in parts)
    if mass == 0:
        return 0.0, None, 0.0
    com = sum(m * c for m, c, _ in parts) / mass

    def perp2(v):
        return float(v @ v - (v @ axis) ** 2)

    inertia = sum(Izz + m * perp2(c - com) for m, c, Izz in parts)  # parallel axes, in the plane
    return mass, com, inertia


def read_chain(path: str | Path, gravity: float = ROS_GRAVITY) -> Chain:
    """The planar chain of a URDF file; :class:`UrdfError` (one line) when it is not one."""
    path = Path(path)
    robot = _load(path)
    links = {link.name: link for link in robot.links}
    frames = {}  # link name -> its frame at the zero configuration, in the base (root link) frame
    chain = _serial(robot)
    root = chain[0].parent if chain else robot.links[0].name
    frames[root] = np.eye(4)
    for j in chain:
        if j.type not in ("revolute", "continuous", "fixed"):
            raise UrdfError(f"joint {j.name}: type {j.type!r}; only revolute, continuous and fixed are supported")
        frames[j.child] = frames[j.parent] @ _origin(j.origin)
    moving = [j for j in chain if j.type != "fixed"]
    if not MIN_LINKS <= len(moving) <= MAX_LINKS:
        name = moving[-1].name if moving else (chain[-1].name if chain else root)
        raise UrdfError(f"joint {name}: {len(moving)} revolute joints; {MIN_LINKS} to {MAX_LINKS} are supported")
    # the bodies: each moving joint's child with what hangs on it through fixed joints
    bodies, current = [], None
    for j in chain:
        if j.type != "fixed":
            current = [j.child]
            bodies.append(current)
        elif current is not None:
            current.append(j.child)
    axes = []
    for j in moving:
        a = frames[j.child][:3, :3] @ (np.array([1.0, 0, 0]) if j.axis is None else np.asarray(j.axis, float))
        if np.linalg.norm(a) == 0:
            raise UrdfError(f"joint {j.name}: zero axis")
        axes.append(a / np.linalg.norm(a))
    a = axes[0]
    for j, ai in zip(moving[1:], axes[1:]):
        if ai @ a < 1 - _TOL:
            raise UrdfError(f"joint {j.name}: axis {np.round(ai, 6).tolist()} is not parallel to joint "
                            f"{moving[0].name}'s {np.round(a, 6).tolist()} (same direction); the chain is not planar")
    points = [frames[j.child][:3, 3] for j in moving]
    if len(bodies[-1]) < 2:
        raise UrdfError(f"joint {moving[-1].name}: the last link needs a tip frame (a fixed joint to a tip link) to "
                        "give its length")
    points.append(frames[bodies[-1][-1]][:3, 3])  # the tip: the last link reached through fixed joints

    def plane(v):
        return v - (v @ a) * a

    dirs, out = [], []
    for i, j in enumerate(moving):
        step = plane(points[i + 1] - points[i])
        L = float(np.linalg.norm(step))
        if L <= _TOL:
            raise UrdfError(f"joint {j.name}: the next joint (or tip) lies on its axis; the link has no length")
        u = step / L
        dirs.append(u)
        mass, com, inertia = _body_inertia([links[n] for n in bodies[i]], [frames[n] for n in bodies[i]], a)
        if mass == 0:
            raise UrdfError(f"link {bodies[i][0]}: no mass (joint {j.name}); the spec needs mass > 0 per link")
        c = plane(com - points[i])
        r = float(c @ u)
        off = float(np.linalg.norm(c - r * u))
        if off > 1e-6 * L:
            raise UrdfError(f"link {bodies[i][0]}: centre of mass {off:.3g} m off the line from joint {j.name} to "
                            "the next; the spec puts it on the link")
        out.append(Link(length=_round(L), mass=_round(mass), com=_round(r), inertia=_round(inertia),
                        viscous=_round(_dyn(j, "damping")), coulomb=_round(_dyn(j, "friction"))))
    g_plane = plane(np.array([0.0, 0.0, -gravity]))
    g = float(np.linalg.norm(g_plane))
    g = 0.0 if g <= _TOL * max(gravity, 1.0) else g
    offsets, ranges = [], []
    for i, j in enumerate(moving):
        if i == 0:
            # q1: the angle of link 1 from the spec's x axis (x = y × a with −y along gravity in the plane);
            # in a horizontal plane no direction is special and x is link 1's direction at zero
            if g:
                y = -g_plane / g
                x = np.cross(y, a)
                offsets.append(math.atan2(float(dirs[0] @ y), float(dirs[0] @ x)))
            else:
                offsets.append(0.0)
            continue
        prev, u = dirs[i - 1], dirs[i]
        bend = math.atan2(float(np.cross(prev, u) @ a), float(prev @ u))
        offsets.append(bend)
        lim = j.limit
        if j.type == "continuous" or lim is None or lim.lower is None or lim.upper is None:
            lo, hi = -math.pi, math.pi
        else:
            lo, hi = float(lim.lower) + bend, float(lim.upper) + bend
        if not lo < hi:
            raise UrdfError(f"joint {j.name}: limits [{lim.lower}, {lim.upper}] are empty")
        ranges.append((max(lo, -2 * math.pi), min(hi, 2 * math.pi)))  # not rounded: a range must not shrink
    arm = Arm(tuple(out), gravity=_round(g), payload=Payload())
    return Chain(arm=arm, q=tuple(ranges), joints=tuple(j.name for j in moving), offsets=tuple(offsets))


def _num(x: float) -> str:
    return repr(float(x))


def spec_text(chain: Chain, source: str = "URDF") -> str:
    """The spec TOML of a chain: the arm as read, uncertainty and controller to review, optional keys commented."""
    arm, n = chain.arm, chain.arm.n
    lines = [f"# Imported from {source} by python -m verify.urdf: joints {', '.join(chain.joints)}.",
             "# q_i (i >= 2) here = the URDF's + " + ", ".join(f"{o:.6g}" for o in chain.offsets[1:])
             + " rad (the bend between links at the URDF's zero);",
             f"# q1 here = the URDF's + {chain.offsets[0]:.6g} rad.",
             "[arm]", f"gravity = {_num(arm.gravity)}   # m/s², along -y of the base frame", ""]
    for k in arm.links:
        lines += ["[[arm.link]]", f"length  = {_num(k.length)}", f"mass    = {_num(k.mass)}",
                  f"com     = {_num(k.r)}", f"inertia = {_num(k.inertia)}", f"viscous = {_num(k.viscous)}",
                  f"coulomb = {_num(k.coulomb)}", ""]
    lines += ["# [arm.payload]", "# mass = 0.5              # kg at the tip", "",
              "# Review: the box the certificate covers (relative ± unless marked).",
              "[uncertainty]", f"mass    = {[0.1] * n}", f"inertia = {[0.1] * n}",
              "q = [" + ", ".join(f"[{_num(lo)}, {_num(hi)}]" for lo, hi in chain.q) + "]   # q2..qn, rad",
              "# payload = 0.5", f"# friction = {[0.2] * n}", f"# disturbance = {[0.0] * n}   # N·m", "",
              "[controller]", f"lambda = {[5.0] * n}", f"eta    = {[0.01] * n}", "tanh_slope = 1000.0", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from .args import OneLineParser

    p = OneLineParser(prog="python -m verify.urdf", description=__doc__.splitlines()[0])
    p.add_argument("urdf", help="the URDF file")
    p.add_argument("--gravity", type=float, default=ROS_GRAVITY,
                   help="m/s² along -z of the URDF's base (default 9.81; 0 for a horizontal arm)")
    args = p.parse_args(argv)
    try:
        if not (math.isfinite(args.gravity) and args.gravity >= 0):
            raise UrdfError(f"--gravity {args.gravity}: must be a finite number >= 0")
        chain = read_chain(args.urdf, args.gravity)
        text = spec_text(chain, Path(args.urdf).name)
        parse_spec(text, args.urdf)  # what is printed must load: the spec's ranges apply to the imported numbers
    except UrdfError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except SpecError as exc:  # a number out of the spec's ranges: say which joint's link it is
        msg = str(exc)
        if msg.startswith("arm.link["):
            msg = f"joint {chain.joints[int(msg[9:msg.index(']')])]}: {msg}"
        print(f"error: {args.urdf}: {msg}", file=sys.stderr)
        return 2
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
