"""The spec: the paper's default, and every kind of bad input refused with one line naming field and value."""

import dataclasses
import subprocess
import sys

import pytest

from verify.spec import DEFAULT_TOML, SpecError, default_spec, parse_spec, spec_sha256

BAD = [
    ("not toml", "arm = [", "not valid TOML"),
    ("unknown section", DEFAULT_TOML + "\n[extra]\nx = 1\n", "extra"),
    ("unknown key", DEFAULT_TOML.replace("tanh_slope = 1000.0", "tanh_slope = 1000.0\nslope = 3"), "controller.slope"),
    ("missing key", DEFAULT_TOML.replace("masses  = [10.0, 1.0]", ""), "arm.masses"),
    ("missing section", DEFAULT_TOML.replace("[uncertainty]", "[uncertainty_]"), "uncertainty_"),
    ("wrong type", DEFAULT_TOML.replace("tanh_slope = 1000.0", 'tanh_slope = "fast"'), "controller.tanh_slope"),
    ("wrong length", DEFAULT_TOML.replace("lengths = [1.0, 1.0]", "lengths = [1.0]"), "arm.lengths"),
    ("bool as number", DEFAULT_TOML.replace("tanh_slope = 1000.0", "tanh_slope = true"), "controller.tanh_slope"),
    ("nan", DEFAULT_TOML.replace("masses  = [10.0, 1.0]", "masses = [nan, 1.0]"), "arm.masses"),
    ("inf", DEFAULT_TOML.replace("lengths = [1.0, 1.0]", "lengths = [inf, 1.0]"), "arm.lengths"),
    ("zero length", DEFAULT_TOML.replace("lengths = [1.0, 1.0]", "lengths = [0.0, 1.0]"), "arm.lengths"),
    ("negative mass", DEFAULT_TOML.replace("masses  = [10.0, 1.0]", "masses = [10.0, -1.0]"), "arm.masses"),
    ("c < 0", DEFAULT_TOML.replace("mass = [0.27, 0.27]", "mass = [-0.1, 0.27]"), "uncertainty.mass"),
    ("c >= 1", DEFAULT_TOML.replace("mass = [0.27, 0.27]", "mass = [0.27, 1.0]"), "uncertainty.mass"),
    ("empty q2", DEFAULT_TOML.replace("q2   = [0.0, 3.141592653589793]", "q2 = [1.0, 1.0]"), "uncertainty.q2"),
    ("reversed q2", DEFAULT_TOML.replace("q2   = [0.0, 3.141592653589793]", "q2 = [3.0, 0.0]"), "uncertainty.q2"),
    ("bad formulation", DEFAULT_TOML.replace('# formulation = "product"', 'formulation = "best"'),
     "controller.formulation"),
    ("bad trajectory kind", DEFAULT_TOML.replace('kind = "circle"', 'kind = "square"'), "trajectory[0].kind"),
    ("bad controller", DEFAULT_TOML + '\ncontrollers = ["pid"]\n', "simulation.controllers"),
]


def test_default_is_the_papers_design():
    s = default_spec()
    assert s.arm.lengths == (1.0, 1.0) and s.arm.masses == (10.0, 1.0)
    assert s.uncertainty.mass == (0.27, 0.27) and s.controller.lambda_ == (5.0, 5.0)
    assert s.controller.eta == (0.01, 0.01) and s.controller.tanh_slope == 1000.0
    assert s.controller.delta == pytest.approx(0.003)
    assert [t.name for t in s.trajectory] == ["circle", "figure8"]
    assert s.simulation.mass_scale == (0.0, 0.27, -0.27)


def test_example_paper_spec_equals_default():
    from pathlib import Path

    from verify.spec import load_spec

    assert load_spec(Path(__file__).parent.parent / "examples" / "paper.toml") == default_spec()


def test_hash_ignores_layout_but_not_values():
    s = default_spec()
    assert spec_sha256(parse_spec(DEFAULT_TOML.replace("[1.0, 1.0]", "[1.0,1.0]"))) == spec_sha256(s)
    assert spec_sha256(dataclasses.replace(s, controller=dataclasses.replace(s.controller, eta=(0.02, 0.01)))) \
        != spec_sha256(s)


@pytest.mark.parametrize("label,text,field", BAD, ids=[b[0] for b in BAD])
def test_bad_spec_is_refused_naming_the_field(label, text, field):
    with pytest.raises(SpecError) as exc:
        parse_spec(text)
    msg = str(exc.value)
    assert field in msg and "\n" not in msg


@pytest.mark.parametrize("label,text,field", BAD[::3], ids=[b[0] for b in BAD[::3]])
def test_cli_refuses_bad_spec_with_exit_2_and_writes_nothing(tmp_path, label, text, field):
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "verify.bounds", str(spec), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in r.stderr
    assert not out.exists()


def test_cli_missing_file_and_bad_flag(tmp_path):
    for args in (["/nonexistent/spec.toml"], ["--frobnicate"]):
        r = subprocess.run([sys.executable, "-m", "verify.bounds", *args], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


def test_omitted_trajectories_default_to_table_ii():
    text = DEFAULT_TOML[:DEFAULT_TOML.index("[[trajectory]]")]
    assert parse_spec(text).trajectory == default_spec().trajectory
