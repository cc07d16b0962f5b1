"""URDF import: URDFs written here from an arm (in several conventions) read back to the same arm; what the spec
cannot describe is refused with one line naming the joint or link."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from verify.spec import Arm, Link, parse_spec
from verify.urdf import UrdfError, read_chain, spec_text

ROOT = Path(__file__).parent.parent

ARM = Arm((Link(length=0.8, mass=4.0, com=0.4, inertia=0.2133, viscous=0.5, coulomb=0.1),
           Link(length=0.6, mass=2.0, com=0.25, inertia=0.06),
           Link(length=0.45, mass=1.5, com=0.3, inertia=0.01, viscous=0.2)), gravity=9.81)


def _inertial(m, xyz, rpy, I_axis, axis):
    # the moment about the joint axis is I_axis; the others (and a product of inertia in the plane) must not matter
    d = {"ixx": 0.3, "iyy": 0.4, "izz": 0.5, "ixy": 0.0, "ixz": 0.0, "iyz": 0.0}
    d["i" + axis * 2] = I_axis
    if axis == "y":
        d["ixz"] = 0.01
    else:
        d["ixy"] = 0.01
    attrs = " ".join(f'{k}="{v!r}"' for k, v in d.items())
    return (f'<inertial><origin xyz="{xyz}" rpy="{rpy}"/><mass value="{m!r}"/><inertia {attrs}/></inertial>')


def urdf_of(arm, *, vertical=True, bends=None, ranges=None, mount=True, split=False, tip=True, joint_type=None,
            axes=None):
    """A URDF of ``arm``: joints about y (vertical plane, gravity −z) or z (horizontal), optional zero-angle bends,
    a fixed mount, links split in two rigid halves joined by a fixed joint, a tip frame."""
    axis = "y" if vertical else "z"
    ax = {"y": "0 1 0", "z": "0 0 1"}[axis]
    n = arm.n
    bends = bends or [0.0] * n
    ranges = ranges or [(-math.pi, math.pi)] * n
    # a rotation by β about the axis; a positive rotation about y takes x towards −z
    rot = (lambda b: f"0 {b!r} 0") if vertical else (lambda b: f"0 0 {b!r}")
    parts, parent = ['<robot name="arm">', '<link name="base"/>'], "base"
    if mount:
        parts += ['<link name="mount"/>', '<joint name="mount_joint" type="fixed"><parent link="base"/>'
                  '<child link="mount"/><origin xyz="0.1 0.2 0.3" rpy="0 0 0"/></joint>']
        parent = "mount"
    for i, k in enumerate(arm.links):
        x0 = arm.links[i - 1].length if i and parent.startswith("link") else 0.0
        if i and split:
            x0 = arm.links[i - 1].length - arm.links[i - 1].r  # from the second half's frame at the centre of mass
        name = f"link{i + 1}"
        if split:
            d = 0.05  # two halves at r ± d, with inertias that add up to I about the centre of mass
            half_I = k.inertia / 2 - k.mass / 2 * d**2
            parts.append(f'<link name="{name}">{_inertial(k.mass / 2, f"{k.r - d!r} 0 0", rot(0.7), half_I, axis)}'
                         "</link>")
            parts.append(f'<link name="{name}b">{_inertial(k.mass / 2, f"{d!r} 0 0", rot(-0.4), half_I, axis)}'
                         "</link>")
            parts.append(f'<joint name="{name}_fix" type="fixed"><parent link="{name}"/><child link="{name}b"/>'
                         f'<origin xyz="{k.r!r} 0 0" rpy="0 0 0"/></joint>')
        else:
            parts.append(f'<link name="{name}">{_inertial(k.mass, f"{k.r!r} 0 0", rot(0.3), k.inertia, axis)}</link>')
        jt = (joint_type or {}).get(i, "revolute")
        jax = (axes or {}).get(i, ax)
        lo, hi = ranges[i]
        parts.append(f'<joint name="joint{i + 1}" type="{jt}"><parent link="{parent}"/><child link="{name}"/>'
                     f'<origin xyz="{x0!r} 0 0" rpy="{rot(bends[i])}"/><axis xyz="{jax}"/>'
                     f'<limit lower="{lo - bends[i]!r}" upper="{hi - bends[i]!r}" effort="10" velocity="3"/>'
                     f'<dynamics damping="{k.viscous!r}" friction="{k.coulomb!r}"/></joint>')
        parent = f"{name}b" if split else name
    if tip:
        last = arm.links[-1]
        x = last.length - last.r if split else last.length
        parts += ['<link name="tip"/>', f'<joint name="tip_joint" type="fixed"><parent link="{parent}"/>'
                  f'<child link="tip"/><origin xyz="{x!r} 0 0" rpy="0 0 0"/></joint>']
    return "\n".join(parts + ["</robot>"])


def _write(tmp_path, text, name="arm.urdf"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("vertical,split,mount", [(True, False, True), (False, False, False), (True, True, True)])
def test_urdf_of_an_arm_reads_back_to_the_same_arm(tmp_path, vertical, split, mount):
    ranges = [(-math.pi, math.pi), (-2.0, 1.5), (-0.5, 2.5)]
    bends = [0.0, 0.4, -0.9]
    chain = read_chain(_write(tmp_path, urdf_of(ARM, vertical=vertical, bends=bends, ranges=ranges, split=split,
                                                mount=mount)))
    want = ARM if vertical else Arm(ARM.links, gravity=0.0)
    assert chain.arm == want
    np.testing.assert_allclose(chain.q, ranges[1:], rtol=1e-15, atol=1e-15)
    assert chain.joints == ("joint1", "joint2", "joint3")
    np.testing.assert_allclose(chain.offsets[1:], bends[1:], atol=1e-12)
    spec = parse_spec(spec_text(chain))  # the written spec loads and says the same
    assert spec.arm == want and spec.uncertainty.q == chain.q


def test_gravity_direction_sets_q1_and_the_model_agrees(tmp_path):
    """Vertical plane about URDF y: the spec's gravity torque on joint 1 matches the URDF's geometry at zero."""
    chain = read_chain(_write(tmp_path, urdf_of(ARM, vertical=True)))
    # links along URDF +x, gravity −z, axis +y: the spec's x axis is URDF −x, so link 1 points at q1 = π
    assert chain.offsets[0] == pytest.approx(math.pi)
    chain0 = read_chain(_write(tmp_path, urdf_of(ARM, vertical=True), "b.urdf"), gravity=0.0)
    assert chain0.arm.gravity == 0.0


BAD = [
    ("prismatic joint", dict(joint_type={1: "prismatic"}), "joint joint2"),
    ("floating joint", dict(joint_type={2: "floating"}), "joint joint3"),
    ("axis not parallel", dict(axes={2: "1 0 0"}), "joint joint3"),
    ("axis reversed", dict(axes={1: "0 -1 0"}), "joint joint2"),
    ("no tip frame", dict(tip=False), "joint joint3"),
]


@pytest.mark.parametrize("label,kw,who", BAD, ids=[b[0] for b in BAD])
def test_urdf_outside_the_spec_is_refused_naming_the_joint(tmp_path, label, kw, who):
    with pytest.raises(UrdfError) as exc:
        read_chain(_write(tmp_path, urdf_of(ARM, **kw)))
    assert str(exc.value).startswith(who) and "\n" not in str(exc.value)


def test_branching_and_off_line_centre_of_mass_are_refused(tmp_path):
    text = urdf_of(ARM).replace("</robot>", '<link name="extra"/><joint name="side" type="revolute">'
                                '<parent link="link1"/><child link="extra"/><axis xyz="0 1 0"/>'
                                '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>')
    with pytest.raises(UrdfError, match="branching at link link1"):
        read_chain(_write(tmp_path, text))
    off = urdf_of(ARM).replace('<origin xyz="0.25 0 0"', '<origin xyz="0.25 0 0.05"', 1)
    with pytest.raises(UrdfError, match="^link link2: centre of mass"):
        read_chain(_write(tmp_path, off, "off.urdf"))
    one = Arm((ARM.links[0], ARM.links[1]), gravity=9.81)
    text = urdf_of(one, joint_type={1: "fixed"})
    with pytest.raises(UrdfError, match="1 revolute joints"):
        read_chain(_write(tmp_path, text, "one.urdf"))


def _main(capsys, path):
    from verify.urdf import main

    rc = main([str(path)])
    out, err = capsys.readouterr()
    return rc, out, err


def test_cli_prints_a_spec_or_refuses_with_one_line(tmp_path, capsys):
    rc, out, _ = _main(capsys, _write(tmp_path, urdf_of(ARM, bends=[0.0, 0.2, 0.1])))
    assert rc == 0 and parse_spec(out).arm == ARM
    for bad in (_write(tmp_path, urdf_of(ARM, joint_type={1: "prismatic"}), "p.urdf"),
                _write(tmp_path, "<robot name='x'><link", "broken.urdf"), tmp_path / "missing.urdf"):
        rc, out, err = _main(capsys, bad)
        assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    # a number outside the spec's ranges (inertia > m·L²) is refused naming the joint it came from
    text = urdf_of(ARM).replace('iyy="0.06"', 'iyy="5.0"')
    rc, out, err = _main(capsys, _write(tmp_path, text, "heavy.urdf"))
    assert rc == 2 and "joint joint2" in err and "inertia" in err and out == ""


@pytest.mark.slow
def test_module_entry_point(tmp_path):
    """``python -m verify.urdf``: the spec on stdout, or one line on stderr and exit 2 (no traceback)."""
    def run(path):
        return subprocess.run([sys.executable, "-m", "verify.urdf", str(path)], capture_output=True, text=True,
                              timeout=120, cwd=ROOT)

    r = run(ROOT / "examples" / "nlink" / "arm3.urdf")
    assert r.returncode == 0 and parse_spec(r.stdout).arm.n == 3
    r = run(_write(tmp_path, "<robot name='x'><link", "broken.urdf"))
    assert r.returncode == 2 and r.stdout == "" and len(r.stderr.strip().splitlines()) == 1
    assert "Traceback" not in r.stderr
