"""Hostile input (issue 8, section 4): one line naming the field and value, exit 2, nothing written, never a hang.

In-process tests cover every range and refusal of the spec and of the JSON reader; the CLI tests run the real
commands as subprocesses (with a timeout) and check exit code, the single stderr line, the absence of a traceback
and that ``--out`` was not created.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from verify.args import writable_dir
from verify.certificate import MAX_JSON_DEPTH, JSONReadError, read_json
from verify.spec import (
    DEFAULT_TOML,
    MAX_SAMPLES,
    Arm,
    BoundSettings,
    Controller,
    Range,
    Simulation,
    SpecError,
    Trajectory,
    Uncertainty,
    _convert,
    default_spec,
    load_spec,
    parse_spec,
    spec_from_dict,
    spec_to_dict,
)

ROOT = Path(__file__).parent.parent
TIMEOUT = 120  # a refusal takes about a second; anything near this is a hang

# TOML section of each dataclass, and which default trajectory carries the optional keys (circle / figure8)
SECTIONS = [("arm", Arm), ("uncertainty", Uncertainty), ("controller", Controller), ("bounds", BoundSettings),
            ("trajectory[0]", Trajectory), ("trajectory[1]", Trajectory), ("simulation", Simulation)]
NOT_IN = {"trajectory[0]": {"length", "width"}, "trajectory[1]": {"radius"}}


def _ranged_fields():
    """(section, TOML key, annotation, Range) of every number field of the spec."""
    out = []
    for section, cls in SECTIONS:
        for f in dataclasses.fields(cls):
            key = "lambda" if f.name == "lambda_" else f.name
            if f.metadata.get("range") is not None and key not in NOT_IN.get(section, ()):
                out.append((section, key, f.type, f.metadata["range"]))
    return out


RANGED = _ranged_fields()


def _set(data: dict, section: str, key: str, value) -> dict:
    data = json.loads(json.dumps(data))  # a deep copy
    if section.startswith("trajectory["):
        data["trajectory"][int(section[11:-1])][key] = value
    else:
        data.setdefault(section, {})[key] = value
    return data


def _outside(r: Range, integer: bool) -> list:
    """Values just outside ``r`` on both sides."""
    below = r.lo - 1 if integer else (r.lo / 10 if r.lo > 0 else r.lo * 10 if r.lo < 0 else -1e-3)
    above = r.hi + 1 if integer else (r.hi if r.hi_open else r.hi * 10)
    return [below, above]


def _refused(exc: pytest.ExceptionInfo, *needles: str) -> str:
    msg = str(exc.value)
    assert "\n" not in msg and len(msg) < 240, msg
    for n in needles:
        assert n in msg, (n, msg)
    return msg


# ---------------------------------------------------------------------------------------------------------------
# the spec's ranges: one table (field metadata), documented and enforced generically
# ---------------------------------------------------------------------------------------------------------------
def test_every_number_of_the_spec_has_a_documented_range():
    for _, cls in SECTIONS:
        for f in dataclasses.fields(cls):
            numeric = any(t in f.type for t in ("float", "int"))
            assert numeric == (f.metadata.get("range") is not None), (cls.__name__, f.name)
            if numeric:
                assert f"Range: {f.metadata['range']}." in f.metadata["doc"], (cls.__name__, f.name)


def test_the_default_spec_lies_inside_every_range():
    data = spec_to_dict(default_spec())
    for section, key, _, r in RANGED:
        table = data["trajectory"][int(section[11:-1])] if section.startswith("trajectory[") else data[section]
        value = table.get(key)  # the canonical data leaves out n-link keys at their defaults (gravity, payload, ...)
        if value is None:
            continue
        for v in value if isinstance(value, list) else [value]:
            assert v in r, (section, key, v)


@pytest.mark.parametrize("section,key,annotation,sane", RANGED, ids=[f"{s}.{k}" for s, k, _, _ in RANGED])
def test_a_value_outside_its_range_is_refused_naming_field_index_and_value(section, key, annotation, sane):
    base = spec_to_dict(default_spec())
    integer = annotation == "int"
    for bad in _outside(sane, integer):
        if annotation.startswith("tuple[tuple"):  # uncertainty.q: one [lo, hi] pair per joint after the first;
            if section == "uncertainty":         # a sines reference's amplitude etc.: one list per joint
                base["uncertainty"].pop("q2", None)
            value, path = [[min(max(0.0, sane.lo), sane.hi), bad]], f"{section}.{key}[0][1]"
        elif "tuple" in annotation:  # the second element of a pair (the first of a list): its index is named
            current = (base["trajectory"][int(section[11:-1])] if section.startswith("trajectory[")
                       else base[section]).get(key) or [1.0, 1.0]
            value, path = list(current), f"{section}.{key}[{1 if 'float, float' in annotation else 0}]"
            value[1 if "float, float" in annotation else 0] = bad
        else:
            value, path = bad, f"{section}.{key}"
        with pytest.raises(SpecError) as exc:
            spec_from_dict(_set(base, section, key, value))
        _refused(exc, f"{path} = ", "out of range", str(sane))


@given(st.data())
def test_every_value_inside_its_range_passes_the_range_check(data):
    section, key, annotation, sane = data.draw(st.sampled_from(RANGED))
    if annotation == "int":
        v = data.draw(st.integers(int(sane.lo), int(sane.hi)))
    else:
        v = data.draw(st.floats(sane.lo, sane.hi, exclude_max=sane.hi_open))
    value = ([[v, v]] if annotation.startswith("tuple[tuple") else [v, v] if "float, float" in annotation
             else [v] if "..." in annotation else v)
    assert _convert(f"{section}.{key}", annotation, value, sane) is not None
    # and the range test agrees with exact rational comparison
    assert (Fraction(sane.lo) <= Fraction(v)) and (Fraction(v) < Fraction(sane.hi) if sane.hi_open
                                                   else Fraction(v) <= Fraction(sane.hi))


EXTREME = [
    ("length 1e308", "lengths = [1.0, 1.0]", "lengths = [1e308, 1.0]", "arm.lengths[0] = 1e+308"),
    ("length 1e-308", "lengths = [1.0, 1.0]", "lengths = [1.0, 1e-308]", "arm.lengths[1] = 1e-308"),
    ("mass -1e308", "masses  = [10.0, 1.0]", "masses = [-1e308, 1.0]", "arm.masses[0] = -1e+308"),
    ("mass 1e-308", "masses  = [10.0, 1.0]", "masses = [1e-308, 1.0]", "arm.masses[0] = 1e-308"),
    ("400-digit integer", "masses  = [10.0, 1.0]", "masses = [1" + "0" * 400 + ", 1.0]",
     "arm.masses[0] = 100000000000... (401-digit integer): too large a number"),
    ("400-digit integer budget", "tanh_slope = 1000.0", "tanh_slope = 1000.0\n[bounds]\nmax_boxes = 9" + "9" * 399,
     "bounds.max_boxes = 999999999999... (400-digit integer): out of range"),
    ("5000-digit integer", "tanh_slope = 1000.0", "tanh_slope = 1" + "0" * 5000, "not valid TOML"),
    ("1e400", "tanh_slope = 1000.0", "tanh_slope = 1e400", "controller.tanh_slope = Infinity: must be finite"),
    ("q2 to 1e308", "q2   = [0.0, 3.141592653589793]", "q2 = [0.0, 1e308]", "uncertainty.q2[1] = 1e+308"),
    ("dt 1e-300", "mass_scale = [0.0, 0.27, -0.27]", "mass_scale = [0.0]\ndt = 1e-300", "simulation.dt = 1e-300"),
    ("tf 1e308", "tf = 5.0", "tf = 1e308", "trajectory[0].tf = 1e+308"),
    ("5000-deep array", "masses  = [10.0, 1.0]", "masses = " + "[" * 5000 + "]" * 5000, "nested too deeply"),
    ("bad element", "masses  = [10.0, 1.0]", 'masses = [10.0, "x"]', 'arm.masses[1] = "x": expected a number'),
    ("bad controller element", "mass_scale = [0.0, 0.27, -0.27]", 'controllers = ["vector", 3]',
     "simulation.controllers[1] = 3: expected a string"),
]


@pytest.mark.parametrize("label,old,new,needle", EXTREME, ids=[e[0] for e in EXTREME])
def test_extreme_magnitudes_and_shapes_give_one_line(label, old, new, needle):
    assert old in DEFAULT_TOML
    with pytest.raises(SpecError) as exc:
        parse_spec(DEFAULT_TOML.replace(old, new, 1))
    _refused(exc, needle)


def test_deeply_nested_data_given_directly_is_refused():
    deep: list = []
    for _ in range(5000):
        deep = [deep]
    with pytest.raises(SpecError) as exc:
        spec_from_dict({**spec_to_dict(default_spec()), "arm": {"lengths": deep, "masses": [1.0, 1.0]}})
    _refused(exc, "nested too deeply")


def test_q2_wider_than_one_period_is_one_period():
    def q2(lo, hi):
        return DEFAULT_TOML.replace("q2   = [0.0, 3.141592653589793]", f"q2 = [{lo!r}, {hi!r}]")

    for lo, hi in ((0.0, 2 * math.pi), (-math.pi, math.pi), (-4 * math.pi, -2 * math.pi)):
        assert parse_spec(q2(lo, hi)).uncertainty.q2 == (lo, hi)
    for lo, hi in ((0.0, math.nextafter(2 * math.pi, 7.0)), (-4 * math.pi, 4 * math.pi), (-3.1416, 3.1416)):
        got_lo, got_hi = parse_spec(q2(lo, hi)).uncertainty.q2
        assert got_lo == lo and got_hi <= hi and got_hi - got_lo < 2 * math.pi + 1e-14
        # the real width is at least 2π: every angle is still covered
        assert Fraction(got_hi) - Fraction(got_lo) >= Fraction(2 * math.pi) + Fraction(1, 10**17)


def test_samples_per_run_and_dt_against_tf():
    def sim(extra):
        return DEFAULT_TOML.replace("mass_scale = [0.0, 0.27, -0.27]", "mass_scale = [0.0]\n" + extra)

    n = parse_spec(sim("dt = 5e-6")).trajectory[0].tf / 5e-6
    assert n == pytest.approx(MAX_SAMPLES)  # at the cap: accepted
    with pytest.raises(SpecError) as exc:
        parse_spec(sim("dt = 4e-6"))
    _refused(exc, "simulation.dt = 4e-06", "output samples")
    with pytest.raises(SpecError) as exc:
        parse_spec(sim("dt = 6.0"))
    _refused(exc, "simulation.dt = 6.0", "longer than trajectory[0].tf")


def test_a_utf8_bom_is_named(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_text(DEFAULT_TOML, encoding="utf-8-sig")
    with pytest.raises(SpecError) as exc:
        load_spec(path)
    _refused(exc, str(path), "byte-order mark (BOM)")
    path.write_text(DEFAULT_TOML, encoding="utf-8")
    assert load_spec(path) == default_spec()


def test_count_limits():
    many = DEFAULT_TOML.replace("mass_scale = [0.0, 0.27, -0.27]", "mass_scale = [" + ", ".join(["0.1"] * 101) + "]")
    with pytest.raises(SpecError) as exc:
        parse_spec(many)
    _refused(exc, "simulation.mass_scale = 101", "at most 100")
    long_name = DEFAULT_TOML.replace('name = "circle"', f'name = "{"c" * 65}"')
    with pytest.raises(SpecError) as exc:
        parse_spec(long_name)
    _refused(exc, "trajectory[0].name")


# ---------------------------------------------------------------------------------------------------------------
# JSON inputs (certificates, metrics.json)
# ---------------------------------------------------------------------------------------------------------------
HOSTILE_JSON = {
    "deep": ("[" * 5000 + "]" * 5000, "nested too deeply"),
    "e400": ('{"a": [1.0, 1e400]}', "1e400 is not a finite"),
    "nan": ('{"a": NaN}', "non-finite number NaN"),
    "infinity": ('{"a": -Infinity}', "non-finite number -Infinity"),
    "bigint": ('{"a": 1' + "0" * 400 + "}", "(401 digits) is too large"),
    "deeper than the cap": ("[" * (MAX_JSON_DEPTH + 1) + "]" * (MAX_JSON_DEPTH + 1), "nested deeper than"),
    "not json": ("{", "not valid JSON"),
}


@pytest.mark.parametrize("name", list(HOSTILE_JSON))
def test_read_json_refuses_with_one_line(tmp_path, name):
    text, needle = HOSTILE_JSON[name]
    path = tmp_path / "x.json"
    path.write_text(text)
    with pytest.raises(JSONReadError) as exc:
        read_json(path)
    _refused(exc, str(path), needle)


def test_read_json_accepts_what_the_project_writes(tmp_path):
    doc = {"a": [[1.5, -2.0], [0.0, 1e-300]], "n": 123456789012345678, "s": "ξ", "nested": [[[[[[1]]]]]]}
    path = tmp_path / "ok.json"
    path.write_text(json.dumps(doc, ensure_ascii=False), encoding="utf-8")
    assert read_json(path) == doc
    exact = "[" * MAX_JSON_DEPTH + "]" * MAX_JSON_DEPTH
    path.write_text(exact)
    assert read_json(path) is not None
    (tmp_path / "bad.json").write_bytes(b'{"a": "\xff"}')
    with pytest.raises(JSONReadError):
        read_json(tmp_path / "bad.json")


# ---------------------------------------------------------------------------------------------------------------
# --out: checked before anything is computed, and the check leaves nothing behind
# ---------------------------------------------------------------------------------------------------------------
def _bad_outs(tmp_path: Path) -> dict[str, tuple[str, str]]:
    """Folders that cannot be written even by root, with a word the refusal must contain."""
    afile = tmp_path / "afile"
    afile.write_text("x")
    link = tmp_path / "dangling"
    if not os.path.lexists(link):
        link.symlink_to(tmp_path / "nowhere" / "deeper")
    return {"under a file": (str(afile / "out"), "is not a folder"),
            "a file": (str(afile), "is not a folder"),
            "proc": ("/proc/smc-verify-test/out", "cannot write there"),
            "dangling symlink": (str(link), "dangling symbolic link"),
            "empty": ("", "empty path")}


@pytest.mark.parametrize("case", ["under a file", "a file", "proc", "dangling symlink", "empty"])
def test_writable_dir_refuses(tmp_path, case):
    import argparse

    text, needle = _bad_outs(tmp_path)[case]
    with pytest.raises(argparse.ArgumentTypeError) as exc:
        writable_dir(text)
    _refused(exc, needle)
    assert not (tmp_path / "nowhere").exists() and (tmp_path / "afile").read_text() == "x"


def test_writable_dir_leaves_nothing_behind(tmp_path):
    new = tmp_path / "a" / "b" / "c"
    assert writable_dir(str(new)) == new
    assert not (tmp_path / "a").exists()  # created to test, removed again
    old = tmp_path / "old"
    old.mkdir()
    (old / "keep.txt").write_text("k")
    assert writable_dir(str(old)) == old
    assert sorted(p.name for p in old.iterdir()) == ["keep.txt"]


# ---------------------------------------------------------------------------------------------------------------
# the real commands
# ---------------------------------------------------------------------------------------------------------------
def _run(*args: str, timeout: float = TIMEOUT) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          env=env, stdin=subprocess.DEVNULL)


def _one_line(r: subprocess.CompletedProcess, code: int, *needles: str) -> str:
    assert r.returncode == code, (r.returncode, r.stdout[-500:], r.stderr[-2000:])
    assert "Traceback" not in r.stderr and "Warning" not in r.stderr, r.stderr[-2000:]
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr[-2000:]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


OUT_CASES = ["under a file", "proc", "dangling symlink", "empty"]
# the default run has one case per fast command; reports (about 5 s to import) and the rest are marked slow
FAST_OUT = {("verify.bounds", "under a file"), ("sim", "proc"), ("sim", "dangling symlink"), ("verify.bounds", "empty")}


@pytest.mark.parametrize("command,case", [
    pytest.param(c, o, marks=[] if (c, o) in FAST_OUT else [pytest.mark.slow])
    for c in ("verify.bounds", "sim", "reports") for o in OUT_CASES])
def test_unwritable_out_fails_first_with_one_line(tmp_path, command, case):
    text, needle = _bad_outs(tmp_path)[case]
    r = _run("-m", command, "--out", text, timeout=60)
    _one_line(r, 2, "--out", needle, repr(text) if text == "" else text)
    assert r.stdout == "" and not (tmp_path / "nowhere").exists()


def _hostile_cert(tmp_path: Path, kind: str) -> Path:
    path = tmp_path / f"{kind}.json"
    path.write_text(HOSTILE_JSON[kind][0])
    return path


@pytest.mark.parametrize("command,kind", [
    ("verify.check", "deep"), ("sim", "e400"), pytest.param("reports", "deep", marks=pytest.mark.slow),
    pytest.param("verify.check", "e400", marks=pytest.mark.slow),
    pytest.param("verify.check", "nan", marks=pytest.mark.slow),
    pytest.param("sim", "deep", marks=pytest.mark.slow),
    pytest.param("sim", "nan", marks=pytest.mark.slow),
    pytest.param("reports", "e400", marks=pytest.mark.slow),
    pytest.param("reports", "bigint", marks=pytest.mark.slow)])
def test_hostile_certificate_is_refused_by_every_command(tmp_path, command, kind):
    cert = _hostile_cert(tmp_path, kind)
    out = tmp_path / "out"
    args = [str(cert)] if command == "verify.check" else ["--out", str(out), "--cert", str(cert)]
    line = _one_line(_run("-m", command, *args), 2, str(cert), HOSTILE_JSON[kind][1])
    assert not out.exists(), line


SPEC_CASES = {  # label: (old, new, needle) applied to DEFAULT_TOML
    e[0]: e[1:] for e in EXTREME if e[0] in ("length 1e308", "400-digit integer", "q2 to 1e308", "5000-deep array",
                                             "bad element", "1e400", "mass 1e-308")}
SPEC_CASES["bom"] = (None, None, "byte-order mark")


@pytest.mark.parametrize("label", [
    pytest.param(k, marks=[] if k in ("bom", "5000-deep array", "q2 to 1e308") else [pytest.mark.slow])
    for k in SPEC_CASES])
def test_cli_refuses_hostile_spec(tmp_path, label):
    old, new, needle = SPEC_CASES[label]
    spec = tmp_path / "spec.toml"
    if old is None:
        spec.write_text(DEFAULT_TOML, encoding="utf-8-sig")
    else:
        spec.write_text(DEFAULT_TOML.replace(old, new, 1))
    out = tmp_path / "out"
    _one_line(_run("-m", "verify.bounds", str(spec), "--out", str(out), timeout=60), 2, needle)
    assert not out.exists()


@pytest.mark.parametrize("extra,needle", [("dt = 1e-300", "simulation.dt = 1e-300"),
                                          ("tf_placeholder", "trajectory[0].tf = 1e+308")])
def test_sim_refuses_dt_and_tf_by_range_before_anything_runs(tmp_path, extra, needle):
    text = (DEFAULT_TOML.replace("tf = 5.0", "tf = 1e308", 1) if extra == "tf_placeholder"
            else DEFAULT_TOML + extra + "\n")
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    out = tmp_path / "out"
    _one_line(_run("-m", "sim", str(spec), "--out", str(out), timeout=60), 2, needle)
    assert not out.exists()


# c so close to 1 that M⁻¹ has no finite bound within a budget of one box: BoundsError, i.e. undecided
UNDECIDED_TOML = (DEFAULT_TOML.replace("mass = [0.27, 0.27]", "mass = [0.999999, 0.999999]")
                  .replace("# [bounds]", "") + "\n")
UNDECIDED_TOML = UNDECIDED_TOML.replace("[[trajectory]]", "[bounds]\nmax_boxes = 1\nstarts = 0\n\n[[trajectory]]", 1)


@pytest.mark.slow
@pytest.mark.parametrize("command", ["sim", "reports"])
def test_undecided_certificate_runs_the_baselines_and_writes_no_certificate(tmp_path, command):
    """No finite bound within the budget is no certificate, not bad input: sim and reports run the baselines (the
    proposed controller skipped with the reason), the report says UNDECIDED, and no certificate.json is written."""
    spec = tmp_path / "c1.toml"
    spec.write_text(UNDECIDED_TOML)
    out = tmp_path / "out"
    r = _run("-m", command, str(spec), "--out", str(out))
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-2000:]
    metrics = json.loads(((out / "sim") if command == "reports" else out).joinpath("metrics.json").read_text())
    assert "certificate undecided" in metrics["skipped"]["proposed"]
    assert "no finite upper bound" in metrics["skipped"]["proposed"]
    assert {m["controller"] for m in metrics["runs"]} == {"componentwise", "vector"}
    assert not (out / "certificate.json").exists()
    if command == "reports":
        html = (out / "report.html").read_text(encoding="utf-8")
        assert 'class="verdict undecided"' in html and "no finite upper bound" in html


@pytest.mark.slow
def test_reports_refuses_a_reference_outside_the_workspace_before_the_certificate(tmp_path):
    spec = tmp_path / "far.toml"
    spec.write_text(DEFAULT_TOML.replace("radius = 0.5", "radius = 1.5", 1))
    out = tmp_path / "out"
    _one_line(_run("-m", "reports", str(spec), "--out", str(out), timeout=60), 2, "trajectory 'circle'",
              "leaves the workspace")
    assert not out.exists()  # no certificate.json left behind


GARBAGE = [None, 5, -1e300, "x", [], {}, [1], [[1, 2]], True]


def _mutations(doc: dict, levels: int = 2):
    """``doc`` with each field of its first ``levels`` levels replaced by each garbage value, resealed."""
    import copy

    from verify.certificate import seal

    paths = [[k] for k in doc if k != "sha256"]
    if levels > 1:
        paths += [[k, j] for k in doc if isinstance(doc[k], dict) for j in doc[k]]
    for path in paths:
        for g in GARBAGE:
            bad = copy.deepcopy(doc)
            cur = bad
            for k in path[:-1]:
                cur = cur[k]
            cur[path[-1]] = g
            bad.pop("sha256", None)
            yield "/".join(path), g, seal(bad)


@pytest.mark.parametrize("levels", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_a_tampered_certificate_never_escapes_as_a_traceback_from_sim_or_reports(levels):
    from report_fixture import fixture_certificate
    from sim_fixture import gains_certificate

    from sim import SimError, prepare
    from verify.check import examine

    spec = default_spec()
    # stand-in bounds (τI − B an M-matrix) keep this quick; the spec section is what sim compares first
    base = {**gains_certificate(spec, B=[[0.2, 0.0], [0.1, 0.2]], M_inv_upper=[[1.0, 1.0], [1.0, 2.0]]),
            "spec": spec_to_dict(spec)}
    prepare(spec, base, refs={})  # the unmutated document is accepted
    for where, g, doc in _mutations(base, levels):
        try:
            prepare(spec, doc, refs={})
        except SimError as exc:
            assert "\n" not in str(exc), (where, g)
    # reports accepts a certificate only through python -m verify.check, whose main turns these exceptions into
    # one line ("malformed certificate: ..."); anything else would escape as a traceback
    for where, g, doc in _mutations(fixture_certificate(), levels):
        try:
            failures, _ = examine(doc)
        except (KeyError, TypeError, ValueError, IndexError, ZeroDivisionError, OverflowError, RecursionError):
            continue
        assert all("\n" not in f for f in failures), (where, g)


@pytest.mark.parametrize("kind", ["/dev/zero", "folder", "fifo", "large", "latin-1"])
def test_input_files_that_would_block_or_fill_memory_are_refused(tmp_path, kind):
    from verify.inputs import JSON_MAX_BYTES, SPEC_MAX_BYTES

    path = {"/dev/zero": Path("/dev/zero"), "folder": tmp_path}.get(kind, tmp_path / "input")
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "large":
        path.write_bytes(b" " * (JSON_MAX_BYTES + 1))
    elif kind == "latin-1":
        path.write_bytes(DEFAULT_TOML.replace("M̃", "M").encode("utf-8") + "# é".encode("latin-1"))
    needle = {"large": "larger than", "latin-1": "not UTF-8 text"}.get(kind, "not a regular file")
    with pytest.raises(SpecError) as exc:
        load_spec(path)
    _refused(exc, str(path), needle if kind != "large" else f"larger than {SPEC_MAX_BYTES}")
    with pytest.raises(JSONReadError) as exc:
        read_json(path)
    _refused(exc, str(path), needle)


@pytest.mark.slow
def test_reports_refuses_a_simulation_of_another_spec_before_the_certificate(tmp_path):
    from report_fixture import fixture_sim

    fixture_sim(tmp_path / "sim", {"spec_sha256": "0" * 64, "sha256": "1" * 64})
    out = tmp_path / "out"
    _one_line(_run("-m", "reports", "--out", str(out), "--sim", str(tmp_path / "sim"), timeout=60), 2,
              "--sim", "made for another spec")
    assert not out.exists()
