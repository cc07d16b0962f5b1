"""The newcomer's path (issue 8, section 5): help text, entry points, one module per command, legends, pins."""

from __future__ import annotations

import importlib
import io
import re
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path
from types import SimpleNamespace

import pytest

from verify.spec import Arm, BoundSettings, Controller, Simulation, Trajectory, Uncertainty

ROOT = Path(__file__).parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
README = (ROOT / "README.md").read_text(encoding="utf-8")
PARSERS = {"verify.bounds": ("verify.cli", "_parser"), "verify.check": ("verify.check", "_parser"),
           "sim": ("sim.__main__", "_parser"), "reports": ("reports.__main__", "_parser")}


def _parser(command: str):
    module, name = PARSERS[command]
    return getattr(importlib.import_module(module), name)()


def _run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          stdin=subprocess.DEVNULL)


@pytest.mark.parametrize("command", list(PARSERS))
def test_help_is_plain_text_and_lists_every_option(command):
    parser = _parser(command)
    text = parser.format_help()
    assert not re.search(r"``|:mod:|:func:|:class:|:data:", text), text  # no raw reStructuredText
    assert "Exit codes" in text
    options = [s for a in parser._actions for s in a.option_strings]
    assert "--help" in options and len(options) >= 2
    for option in options:
        assert option in text, (command, option)
    # the description keeps its line breaks (RawDescriptionHelpFormatter), so paragraphs stay readable
    assert "\n\nExit codes" in text


def test_verify_check_help_works_as_a_command():
    r = _run("-m", "verify.check", "--help", timeout=60)
    assert r.returncode == 0 and "--rederive" in r.stdout and "CERT.json" in r.stdout and r.stderr == ""


def test_entry_points_name_the_mains():
    scripts = PYPROJECT["project"]["scripts"]
    assert set(scripts) == {"smc-bounds", "smc-check", "smc-sim", "smc-report"}
    for script, target in scripts.items():
        module, func = target.split(":")
        main = getattr(importlib.import_module(module), func)
        assert callable(main)
        # the help names the command as it was called: the script, or python -m MODULE
        command = {"smc-bounds": "verify.bounds", "smc-check": "verify.check", "smc-sim": "sim",
                   "smc-report": "reports"}[script]
        saved = sys.argv[0]
        try:
            sys.argv[0] = f"/somewhere/bin/{script}"
            assert _parser(command).prog == script
            sys.argv[0] = "/somewhere/bin/pytest"
            assert _parser(command).prog == f"python -m {command}"
        finally:
            sys.argv[0] = saved


# Counts how often the code of verify/bounds is executed (import or runpy): builtins.exec raises the audit
# event "exec" with the code object, for a module import as for ``python -m``. The old layout ran it twice.
_COUNT_EXECS = """
import runpy, sys
seen = []
def hook(event, args):
    if event == "exec" and args and hasattr(args[0], "co_filename"):
        name = args[0].co_filename.replace("\\\\", "/")
        if name.endswith(("verify/bounds.py", "verify/bounds/__init__.py")) and args[0].co_name == "<module>":
            seen.append(name)
sys.addaudithook(hook)
sys.argv = ["verify.bounds", sys.argv[1], "--check", "--no-max-uncertainty", "--quiet"]
try:
    runpy.run_module("verify.bounds", run_name="__main__", alter_sys=True)
except SystemExit as exc:
    code = exc.code
print(len(seen), code)
"""


@pytest.mark.slow
def test_python_m_verify_bounds_executes_the_module_once(tmp_path):
    from test_hostile import UNDECIDED_TOML  # reaches verify.bounds from the CLI quickly (one-box budget)

    spec = tmp_path / "c1.toml"
    spec.write_text(UNDECIDED_TOML)
    r = _run("-c", _COUNT_EXECS, str(spec))
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.strip().splitlines()
    assert lines[-1] == "1 1", r.stdout  # executed once; exit 1 = undecided
    assert lines[0].startswith("UNDECIDED: ")


def test_bounds_main_is_a_thin_shim():
    main = (ROOT / "verify" / "bounds" / "__main__.py").read_text(encoding="utf-8")
    assert "from verify.cli import main" in main and "def " not in main


def _cli_summary(doc) -> str:
    from rich.console import Console

    from verify.cli import summary

    console = Console(record=True, width=200, file=io.StringIO())
    summary(doc, console)
    return console.export_text()


@pytest.mark.slow
def test_every_status_word_printed_by_verify_bounds_is_explained_under_its_table():
    from certdoc import document

    from verify.cli import BOUNDS_LEGEND, MAXUNC_LEGEND, XI_LEGEND

    doc = document()
    doc["max_uncertainty"] = {f: {"uniform": 0.4, "uniform_tau": 0.39, "incremental": 0.28,
                                  "frontier": [[0.1, 0.2]]} for f in doc["xi"]}
    text = _cli_summary(doc)
    statuses = {s for b in doc["bounds"].values()
                for s in ([b["status"]] if isinstance(b["status"], str) else sum(b["status"], []))}
    assert statuses
    for word in statuses | {"closed", "budget", "zero"}:  # what this document prints, and every other status
        assert f"{word} = " in BOUNDS_LEGEND, word
    for legend in (BOUNDS_LEGEND, XI_LEGEND, MAXUNC_LEGEND):
        assert legend.split(";")[0][:60] in text.replace("\n", " ")
    for word in ("True = ", "False = ", "None = "):
        assert word in XI_LEGEND
    for column in ("uniform c", "incremental", "frontier points"):
        assert column in MAXUNC_LEGEND


def test_every_column_of_the_sim_table_is_explained_in_its_legend():
    from sim.__main__ import LEGEND, _table

    run = {"name": "proposed-circle-p0", "in_certified_box": True, "INE": 0.1, "INU": 2.0,
           "peak_torque": [1.0, 2.0], "reach_time": [0.1, None], "reachability_violations": 0}
    table = _table(SimpleNamespace(metrics=[run], reference=[{"trajectory": "circle", "INU": 1.5}]))
    headers = [str(c.header) for c in table.columns][1:]
    assert headers
    for h in headers:
        key = h.replace("peak |u1|", "peak |u_i|").replace("peak |u2|", "peak |u_i|").replace(
            "reach t1", "reach t_i").replace("reach t2", "reach t_i")
        assert key in LEGEND, h
    assert "torque floor" in LEGEND and "NO" in LEGEND


def test_readme_states_python_the_venv_and_the_entry_points():
    assert "Python ≥ 3.11" in README and ".venv/bin/python" in README
    for script in PYPROJECT["project"]["scripts"]:
        assert f"`{script}`" in README, script
    assert "../shared" not in README and "paper.md" not in README  # the paper is cited, not pointed at
    assert "Component-wise Sliding Mode Controller for a Two-Link Manipulator" in " ".join(README.split())


def test_readme_explains_every_status_word():
    for word in ("`closed`", "`budget`", "`zero`", "frontier points", "`undecided`", "in box", "violations"):
        assert word in README, word


def _ranged():
    for section, cls in (("arm", Arm), ("uncertainty", Uncertainty), ("controller", Controller),
                         ("bounds", BoundSettings), ("trajectory", Trajectory), ("simulation", Simulation)):
        for f in cls.__dataclass_fields__.values():
            if f.metadata.get("range") is not None:
                yield f"{section}.{'lambda' if f.name == 'lambda_' else f.name}", str(f.metadata["range"])


def test_readme_table_of_ranges_matches_the_spec():
    section = README[README.index("## Input ranges and refusals"):]
    section = section[:section.index("\n## ", 4)]
    rows = {line.split("|")[1].strip(): line for line in section.splitlines() if line.startswith("| `")}
    for path, text in _ranged():
        assert f"`{path}`" in rows, path
        assert text in rows[f"`{path}`"], (path, text, rows[f"`{path}`"])


def _pins() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text(encoding="utf-8").splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        name, sep, version = line.partition("==")
        assert sep and version and " " not in line, line  # name==version lines only
        pins[name.lower().replace("_", "-")] = version
    return pins


def test_constraints_pin_every_dependency_and_match_what_is_installed():
    pins = _pins()
    assert "smc-verify" not in pins  # the project itself is not pinned
    wanted = PYPROJECT["project"]["dependencies"] + PYPROJECT["project"]["optional-dependencies"]["test"]
    for req in wanted:
        name = re.split(r"[<>=!~\[ ]", req, maxsplit=1)[0].lower().replace("_", "-")
        assert name in pins, name
    # the tests run against the pinned numerical stack: a silent upgrade would show here first
    from verify.certificate import NUMERICAL_PACKAGES

    for dist in NUMERICAL_PACKAGES:
        assert metadata.version(dist) == pins[dist], dist


def test_ci_and_readme_install_with_the_constraints():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert 'pip install -q -c constraints.txt -e ".[test]"' in ci
    assert "-c constraints.txt" in README and "pip freeze --exclude-editable" in README
