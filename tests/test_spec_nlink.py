
"""The n-link description in the spec: parsed, canonical, validated field by field, and refused (for now) by the
2-link engine with one line."""

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from verify.spec import (
    DEFAULT_TOML,
    Arm,
    Link,
    Payload,
    SpecError,
    Uncertainty,
    default_spec,
    paper_class_violation,
    parse_spec,
    require_paper_class,
    spec_from_dict,
    spec_sha256,
    spec_to_dict,
)

ROOT = Path(__file__).parent.parent
REST = DEFAULT_TOML[DEFAULT_TOML.index("[controller]"):]  # controller, trajectories, simulation of the paper
PAPER_ARM = DEFAULT_TOML[:DEFAULT_TOML.index("[controller]")]

THREE = """
[arm]
gravity = 9.81
[[arm.link]]
length = 0.8
mass = 4.0
com = 0.4
inertia = 0.2133
viscous = 0.5
coulomb = 0.1
[[arm.link]]
length = 0.6
mass = 2.0
com = 0.3
inertia = 0.06
[[arm.link]]
length = 0.4
mass = 1.0
[arm.payload]
mass = 0.5
[uncertainty]
mass = [0.2, 0.2, 0.2]
inertia = [0.2, 0.2, 0.0]
payload = 0.5
friction = [0.1, 0.0, 0.0]
disturbance = [2.0, 1.0, 0.5]
q = [[-3.1416, 3.1416], [-1.0, 2.0]]
[controller]
lambda = [5.0, 5.0, 5.0]
eta = [0.01, 0.01, 0.01]
tanh_slope = 1000.0
"""


def test_three_link_description_is_parsed():
    s = parse_spec(THREE)
    arm, unc = s.arm, s.uncertainty
    assert arm.n == 3 and arm.gravity == 9.81 and arm.payload.mass == 0.5
    assert arm.lengths == (0.8, 0.6, 0.4) and arm.masses == (4.0, 2.0, 1.0)
    assert arm.links[0] == Link(length=0.8, mass=4.0, com=0.4, inertia=0.2133, viscous=0.5, coulomb=0.1)
    assert arm.links[2].com is None and arm.links[2].r == 0.4  # default: a point mass at the link's end
    # [-3.1416, 3.1416] is wider than one period: it is the period from -3.1416 (the same set of angles)
    one = (-3.1416, math.nextafter(math.nextafter(-3.1416 + 2 * math.pi, 4.0), 4.0))
    assert unc.q == (one, (-1.0, 2.0)) and unc.q2 == one
    assert unc.inertia == (0.2, 0.2, 0.0) and unc.payload == 0.5 and unc.disturbance == (2.0, 1.0, 0.5)
    assert s.controller.lambda_ == (5.0, 5.0, 5.0)
    assert not arm.is_point_mass_pair and paper_class_violation(s) == "arm.link = 3 links"


def test_canonical_round_trip_and_layout_independent_hash():
    s = parse_spec(THREE)
    assert spec_from_dict(spec_to_dict(s)) == s
    # the paper's arm written as [[arm.link]] tables (com at the end, given or not) and with q for q2
    links = PAPER_ARM.replace("lengths = [1.0, 1.0]      # L1, L2 in m\n", "").replace(
        "masses  = [10.0, 1.0]     # nominal M1, M2 in kg (point masses, planar, no gravity)\n",
        "[[arm.link]]\nlength = 1.0\nmass = 10.0\ncom = 1.0\n[[arm.link]]\nlength = 1.0\nmass = 1.0\n")
    links = links.replace("[arm]\n", "").replace("[uncertainty]", "[uncertainty]\ninertia = [0.0, 0.0]")
    links = links.replace("q2   = [0.0, 3.141592653589793]", "q = [[0.0, 3.141592653589793]]")
    other = parse_spec(links + REST)
    assert other == default_spec() and spec_sha256(other) == spec_sha256(default_spec())
    assert spec_to_dict(default_spec())["arm"] == {"lengths": [1.0, 1.0], "masses": [10.0, 1.0]}
    assert set(spec_to_dict(default_spec())["uncertainty"]) == {"mass", "q2"}
    assert spec_sha256(s) != spec_sha256(dataclasses.replace(s, arm=dataclasses.replace(s.arm, gravity=9.8)))


def test_old_constructors_still_work():
    arm = Arm(lengths=(1.0, 2.0), masses=(3.0, 4.0))
    assert arm.links == (Link(1.0, 3.0), Link(2.0, 4.0)) and arm.is_point_mass_pair
    moved = dataclasses.replace(arm, lengths=(1.5, 2.5), masses=(3.0, 4.5))
    assert moved.lengths == (1.5, 2.5) and moved.masses == (3.0, 4.5) and moved.links[1].r == 2.5
    s = default_spec().replace_uncertainty(0.1, 0.2)
    assert s.uncertainty.mass == (0.1, 0.2) and s.uncertainty.q2 == default_spec().uncertainty.q2


def _three(old, new):
    assert old in THREE, old
    return THREE.replace(old, new, 1)


BAD = [
    ("one link", PAPER_ARM.replace("[1.0, 1.0]", "[1.0]", 1) + REST, "arm.lengths"),
    ("seven links", "[arm]\n" + "[[arm.link]]\nlength = 1.0\nmass = 1.0\n" * 7, "arm.link"),
    ("both layouts", _three("gravity = 9.81", "gravity = 9.81\nlengths = [1.0, 1.0, 1.0]"), "arm.lengths"),
    ("com beyond the link", _three("com = 0.4", "com = 0.9"), "arm.link[0].com"),
    ("negative com", _three("com = 0.3", "com = -0.1"), "arm.link[1].com"),
    ("com 0 without inertia", _three("com = 0.3\ninertia = 0.06", "com = 0.0"), "arm.link[1].com"),
    ("inertia too large", _three("inertia = 0.2133", "inertia = 3.0"), "arm.link[0].inertia"),
    ("negative viscous", _three("viscous = 0.5", "viscous = -0.5"), "arm.link[0].viscous"),
    ("negative coulomb", _three("coulomb = 0.1", "coulomb = -1"), "arm.link[0].coulomb"),
    ("zero link length", _three("length = 0.6", "length = 0.0"), "arm.link[1].length"),
    ("zero link mass", _three("mass = 2.0", "mass = 0"), "arm.link[1].mass"),
    ("unknown link key", _three("mass = 1.0", "mass = 1.0\ncolor = 3"), "arm.link[2].color"),
    ("negative gravity", _three("gravity = 9.81", "gravity = -9.81"), "arm.gravity"),
    ("negative payload", _three("mass = 0.5\n[uncertainty]", "mass = -0.5\n[uncertainty]"), "arm.payload.mass"),
    ("mass count", _three("mass = [0.2, 0.2, 0.2]", "mass = [0.2, 0.2]"), "uncertainty.mass"),
    ("inertia count", _three("inertia = [0.2, 0.2, 0.0]", "inertia = [0.2]"), "uncertainty.inertia"),
    ("inertia unc >= 1", _three("inertia = [0.2, 0.2, 0.0]", "inertia = [0.2, 1.0, 0.0]"), "uncertainty.inertia"),
    ("payload unc > 1", _three("payload = 0.5", "payload = 1.5"), "uncertainty.payload"),
    ("friction unc < 0", _three("friction = [0.1, 0.0, 0.0]", "friction = [-0.1, 0.0, 0.0]"),
     "uncertainty.friction"),
    ("negative disturbance", _three("disturbance = [2.0, 1.0, 0.5]", "disturbance = [2.0, -1.0, 0.5]"),
     "uncertainty.disturbance"),
    ("q count", _three("q = [[-3.1416, 3.1416], [-1.0, 2.0]]", "q = [[-3.1416, 3.1416]]"), "uncertainty.q"),
    ("q not pairs", _three("q = [[-3.1416, 3.1416], [-1.0, 2.0]]", "q = [1.0, 2.0]"), "uncertainty.q"),
    ("empty q3 range", _three("[-1.0, 2.0]]", "[2.0, 1.0]]"), "uncertainty.q[1]"),
    ("q beyond 4π", _three("[-1.0, 2.0]]", "[-1.0, 13.0]]"), "uncertainty.q[1][1]"),
    ("q and q2", _three("q = [[", "q2 = [0.0, 1.0]\nq = [["), "uncertainty.q2"),
    ("lambda count", _three("lambda = [5.0, 5.0, 5.0]", "lambda = [5.0, 5.0]"), "controller.lambda"),
    ("eta count", _three("eta = [0.01, 0.01, 0.01]", "eta = [0.01]"), "controller.eta"),
]


@pytest.mark.parametrize("label,text,field", BAD, ids=[b[0] for b in BAD])
def test_bad_nlink_spec_is_refused_naming_the_field(label, text, field):
    with pytest.raises(SpecError) as exc:
        parse_spec(text)
    msg = str(exc.value)
    assert msg.startswith(field) and "\n" not in msg, msg


OUTSIDE = [
    ("arm.gravity", "[arm]\ngravity = 9.81\n"),
    ("arm.payload.mass", "[arm.payload]\nmass = 1.0\n"),
    ("uncertainty.disturbance", "[uncertainty]\ndisturbance = [1.0, 0.0]\n"),
]


def _paper_with(extra: str) -> str:
    """The paper's spec with one more key in [arm], [arm.payload] or [uncertainty]."""
    head, _, body = extra.partition("\n")
    if head == "[arm.payload]":
        return DEFAULT_TOML.replace("[uncertainty]", extra + "\n[uncertainty]")
    return DEFAULT_TOML.replace(head + "\n", head + "\n" + body, 1)


@pytest.mark.parametrize("field,extra", OUTSIDE, ids=[o[0] for o in OUTSIDE])
def test_the_paper_class_predicate_names_the_first_field_outside(field, extra):
    s = parse_spec(_paper_with(extra))
    assert paper_class_violation(s).startswith(field)
    with pytest.raises(SpecError, match=field):
        require_paper_class(s)
    assert paper_class_violation(default_spec()) is None and require_paper_class(default_spec()) == default_spec()


@pytest.mark.parametrize("module", [pytest.param("reports", marks=pytest.mark.slow)])
def test_reports_refuse_a_spec_outside_the_paper_class_with_one_line(tmp_path, module):
    """verify.bounds certifies and sim simulates any planar chain (tests/test_sim_nlink.py); the report is still
    the paper's (issue 10)."""
    spec = tmp_path / "arm3.toml"
    spec.write_text(THREE)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", module, str(spec), "--out", str(out)], capture_output=True, text=True,
                       timeout=120, cwd=ROOT)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "arm.link = 3 links" in lines[0], r.stderr
    assert not out.exists()


@st.composite
def nlink_specs(draw):
    n = draw(st.integers(2, 6))
    pos = st.floats(0.1, 5.0)
    links = []
    for _ in range(n):
        L, m = draw(pos), draw(pos)
        com = draw(st.one_of(st.none(), st.floats(0.05, 1.0).map(lambda f, L=L: f * L)))
        links.append(Link(length=L, mass=m, com=com, inertia=draw(st.floats(0, 0.5)) * m * L**2,
                          viscous=draw(st.sampled_from([0.0, 0.3])), coulomb=draw(st.sampled_from([0.0, 0.1]))))
    arm = Arm(tuple(links), gravity=draw(st.sampled_from([0.0, 9.81])), payload=Payload(draw(st.floats(0, 2))))
    rel = st.lists(st.floats(0, 0.9), min_size=n, max_size=n).map(tuple)
    unc = Uncertainty(mass=draw(rel), q=tuple((-1.0, 2.0) for _ in range(n - 1)), inertia=draw(rel),
                      payload=draw(st.floats(0, 1)), friction=draw(rel), disturbance=draw(rel))
    base = default_spec()
    ctl = dataclasses.replace(base.controller, lambda_=(5.0,) * n, eta=(0.01,) * n)
    # trajectory=(): the default references of this arm (the paper's task-space two need its geometry)
    return dataclasses.replace(base, arm=arm, uncertainty=unc, controller=ctl, trajectory=())


@settings(max_examples=60, deadline=None)
@given(nlink_specs())
def test_any_nlink_spec_round_trips_through_its_canonical_data(spec):
    data = json.loads(json.dumps(spec_to_dict(spec)))
    back = spec_from_dict(data)
    assert back == spec and spec_sha256(back) == spec_sha256(spec)
    # the compact layout: point-mass arms keep the paper's keys, others write one table per link
    assert ("lengths" in data["arm"]) == all(k.is_point_mass for k in spec.arm.links)
