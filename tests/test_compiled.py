"""The on-disk cache of compiled CasADi functions (sim/compiled.py) and the loop's simulation.compile switch."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from sim import compiled
from sim.campaign.runs import build_loop, context
from sim.closedloop import ClosedLoop
from tests.test_campaign import SHORT
from verify.spec import SpecError, parse_spec, spec_sha256, spec_to_dict

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache of this test's own."""
    monkeypatch.setenv("SMC_VERIFY_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache" / "compiled"


@pytest.fixture(scope="module")
def short():
    """The short random-disturbance loop of the campaign tests (two joints, 0.5 s), in the virtual machine."""
    spec = parse_spec(SHORT)
    return spec, build_loop(context(spec_to_dict(spec), None, "componentwise", "circle", compile=False))[1]


def _small():
    """A small SX function (virtual machine) and how to build it with options: cheap to compile."""
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    out = [ca.vertcat(ca.sin(x[0]) * p[0] + ca.tanh(1000 * x[1]), ca.sqrt(x[2] * p[1]) - x[0] * x[1] / p[0])]
    return ca.Function("small", [x, p], out), lambda jit: ca.Function("small", [x, p], out, jit)


def _vm_and_compiled(fun_and_build):
    vm, build = fun_and_build
    return vm, compiled.compiled(vm, build)


def _same_run(a, b):
    """Two runs equal to the last bit: every array, the quadratures and the solver's path (its counts of steps,
    right-hand sides, ...; CasADi's n_call_jacF counts over the integrator's life)."""
    assert a.arrays.keys() == b.arrays.keys()
    for k in a.arrays:
        assert np.array_equal(a.arrays[k], b.arrays[k]), k
    assert (a.INE, a.INU, a.INU_L2) == (b.INE, b.INU, b.INU_L2)
    path = {k: v for k, v in a.stats.items() if k != "n_call_jacF"}
    assert path == {k: v for k, v in b.stats.items() if k != "n_call_jacF"} and path["nsteps"] > 0


def test_a_compiler_is_there():
    """The rest of this file compiles: the machine (and CI) has gcc and CasADi's shell compiler."""
    assert compiled.jit_options() is not None and compiled.jit_options()["jit_options"]["flags"] == list(compiled.FLAGS)


def test_the_key_is_the_same_in_another_process_and_changes_with_the_problem(short):
    """Function.serialize() is deterministic: a fresh process computes the same key for the same loop; another
    tolerance or another horizon is another key."""
    spec, loop = short
    vm = ca.integrator(loop._fname, "cvodes", loop._dae, 0.0, loop.tgrid, loop._opts)
    key = compiled.cache_key(vm)
    code = ("import casadi as ca\nfrom sim import compiled\nfrom sim.campaign.runs import build_loop, context\n"
            "from tests.test_campaign import SHORT\nfrom verify.spec import parse_spec, spec_to_dict\n"
            "loop = build_loop(context(spec_to_dict(parse_spec(SHORT)), None, 'componentwise', 'circle', "
            "compile=False))[1]\n"
            "print(compiled.cache_key(ca.integrator(loop._fname, 'cvodes', loop._dae, 0.0, loop.tgrid, loop._opts)))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.stdout.strip() == key and len(key) == 64
    tighter = ca.integrator(loop._fname, "cvodes", loop._dae, 0.0, loop.tgrid, {**loop._opts, "reltol": 1e-9})
    shorter = ca.integrator(loop._fname, "cvodes", loop._dae, 0.0, loop.tgrid[:-1], loop._opts)
    assert len({key, compiled.cache_key(tighter), compiled.cache_key(shorter)}) == 3


def test_a_cache_hit_runs_as_a_fresh_compile_and_as_the_virtual_machine(short, cache):
    """Cold: compiled and stored; warm: loaded; both runs equal the virtual machine's to the last bit (gcc -O2
    -ffp-contract=off, no fast-math), also for the batch mode's final-value integrator."""
    spec, vm = short
    cold = ClosedLoop(spec, vm.model, vm.ref, vm.law, compile=True)
    assert {k: b.how for k, b in cold.builds.items()} == {"integrator": "compiled", "grid": "compiled"}
    assert len(list(cache.glob("*.casadi"))) == 2 and not list(cache.glob("*.tmp"))
    warm = ClosedLoop(spec, vm.model, vm.ref, vm.law, compile=True)
    assert {k: b.how for k, b in warm.builds.items()} == {"integrator": "cache", "grid": "cache"}
    assert warm.compiled and not vm.compiled
    masses = np.asarray(spec.arm.masses) * [1.2, 0.9]
    kw = {"amplitude": [1.5, -0.4], "disturbance_seed": 7, "offset": [0.01, 0.0]}
    ref = vm.simulate(masses, **kw)
    _same_run(cold.simulate(masses, **kw), ref)
    _same_run(warm.simulate(masses, **kw), ref)
    pts = np.asarray(spec.arm.masses) * np.array([[1.0, 1.0], [1.27, 0.8]])
    a, b = vm.simulate_batch(pts), warm.simulate_batch(pts)
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_a_corrupt_cache_entry_is_recompiled(short, cache):
    """A byte flipped in a stored integrator fails its checksum: the loop compiles again, replaces the entry, and
    runs as the virtual machine does; the next loop loads the repaired entry."""
    spec, vm = short
    first = ClosedLoop(spec, vm.model, vm.ref, vm.law, compile=True)
    path = Path(first.builds["integrator"].detail)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x20
    path.write_bytes(bytes(data))
    again = ClosedLoop(spec, vm.model, vm.ref, vm.law, compile=True)
    assert again.builds["integrator"].how == "compiled" and "checksum" in again.builds["integrator"].detail
    assert again.builds["grid"].how == "cache"
    _same_run(again.simulate(spec.arm.masses), vm.simulate(spec.arm.masses))
    assert ClosedLoop(spec, vm.model, vm.ref, vm.law, compile=True).builds["integrator"].how == "cache"


def _with_key(entry: bytes, key: str, payload: bytes | None = None) -> bytes:
    """``entry`` (a stored entry) with the header's key replaced and, if given, another payload with its valid
    checksum: a well-formed entry whose library is the original's."""
    head, _, body = entry.partition(b"\n")
    f = head.decode().split(" ")
    body = body if payload is None else payload
    return " ".join([f[0], key, hashlib.sha256(body).hexdigest(), *f[3:]]).encode() + b"\n" + body


@pytest.mark.parametrize("damage", ["truncated", "empty", "other key", "garbage payload", "library changed",
                                    "library gone", "another function"])
def test_a_bad_entry_never_gives_a_wrong_function(cache, damage):
    """Whatever sits under the key — half a file, another key's header, a payload CasADi cannot read, a library
    changed or removed, or a valid compiled function of another problem (checksums and all) — is rejected and the
    function compiled again."""
    vm, first = _vm_and_compiled(_small())
    assert first.how == "compiled"
    path = Path(first.detail)
    key = path.stem
    lib = cache / path.read_bytes().split(b"\n", 1)[0].decode().split(" ")[3]
    assert [p.suffix for p in lib.iterdir()] == [".so"]  # sources and objects removed
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[:1000])
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "other key":
        path.write_bytes(_with_key(path.read_bytes(), "0" * 64))
    elif damage == "garbage payload":
        path.write_bytes(_with_key(path.read_bytes(), key, b"not a serialized casadi function"))
    elif damage == "library changed":
        so = next(lib.iterdir())
        data = bytearray(so.read_bytes())
        data[len(data) // 2] ^= 0x01
        so.unlink()  # a new file: this process has the old one mapped (libraries are never rewritten in place)
        so.write_bytes(bytes(data))
    elif damage == "library gone":
        shutil.rmtree(lib)
    else:  # a real compiled function of the same signature that computes something else, stored under this key
        x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
        wrong = [ca.vertcat(x[0] + p[0], x[1] * p[1])]
        other = compiled.compiled(ca.Function("small", [x, p], wrong),
                                  lambda jit: ca.Function("small", [x, p], wrong, jit))
        path.write_bytes(_with_key(Path(other.detail).read_bytes(), key))
    again = compiled.compiled(*_small())
    assert again.how == "compiled" and "cache entry replaced" in again.detail, again
    args = [np.array([0.3, -0.002, 0.7]), np.array([1.3, 0.4])]
    assert np.array_equal(np.asarray(again.function(*args)), np.asarray(vm(*args)))
    assert compiled.compiled(*_small()).how == "cache"


def test_no_compiler_or_a_failed_compilation_falls_back_to_the_virtual_machine(short, cache, monkeypatch):
    """Without gcc nothing is compiled or written; a compiler error leaves the virtual machine's function."""
    vm, build = _small()

    def broken(jit):
        raise RuntimeError("Error in Function::Function\n.../shell_compiler.cpp: Compilation failed")

    failed = compiled.compiled(vm, broken)
    assert failed.how == "vm" and failed.function is vm and "Compilation failed" in failed.detail
    monkeypatch.setattr(compiled, "_compiler_id", lambda: None)
    none = compiled.compiled(vm, build)
    assert none.how == "vm" and none.function is vm and "no C compiler" in none.detail
    spec, loop = short
    plain = ClosedLoop(spec, loop.model, loop.ref, loop.law, compile=True)
    assert not plain.compiled and plain.builds["grid"].how == "vm"
    assert list(cache.iterdir()) == []  # the failed compilation's folder removed, nothing stored
    _same_run(plain.simulate(spec.arm.masses), loop.simulate(spec.arm.masses))


def test_a_failed_write_leaves_no_partial_file_and_the_old_entry(cache, monkeypatch):
    """The entry is written to a temporary file and moved into place: when the move fails the temporary file and
    the new library are removed and the previous entry stays as it was (a concurrent reader sees one or the
    other); the function compiled meanwhile is still used."""
    first = compiled.compiled(*_small())
    path = Path(first.detail)
    before = sorted(p.name for p in cache.iterdir())

    def no_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(compiled.os, "replace", no_replace)
    path.write_bytes(b"")  # force a recompilation, whose store then fails
    again = compiled.compiled(*_small())
    assert again.how == "compiled" and again.detail.startswith("not stored: disk full")
    assert sorted(p.name for p in cache.iterdir()) == before and path.read_bytes() == b""
    args = [np.array([0.3, -0.002, 0.7]), np.array([1.3, 0.4])]
    assert np.array_equal(np.asarray(again.function(*args)), np.asarray(first.function(*args)))


def test_the_least_recently_used_entries_go_when_the_cache_is_full(cache, monkeypatch):
    """Past MAX_BYTES the entries used longest ago go with their libraries, never the one just written; a load
    counts as a use; a library folder no entry names goes after an hour."""
    vm, build = _small()
    first = Path(compiled.compiled(vm, build).detail)
    cache.joinpath("older.casadi").write_bytes(b"x" * 1000)
    cache.joinpath("old.casadi").write_bytes(b"x" * 1000)
    orphan = cache / "0123456789abcdef-orphan"
    orphan.mkdir()
    (orphan / "lib.so").write_bytes(b"x" * 10)
    os.utime(cache / "older.casadi", (1.0e9, 1.0e9))
    os.utime(cache / "old.casadi", (1.2e9, 1.2e9))
    os.utime(first, (1.1e9, 1.1e9))
    assert compiled.compiled(vm, build).how == "cache" and first.stat().st_mtime > 1.5e9  # a load touches it
    total = sum(f.stat().st_size for f in cache.rglob("*") if f.is_file()) - 10
    monkeypatch.setattr(compiled, "MAX_BYTES", total - 1)
    compiled._prune(cache, keep=None)
    assert (orphan.exists(), (cache / "older.casadi").exists(), (cache / "old.casadi").exists()) == (
        True, False, True)  # the orphan is young; the least recently used entry went
    os.utime(orphan, (1e9, 1e9))
    monkeypatch.setattr(compiled, "MAX_BYTES", 0)
    compiled._prune(cache, keep=first)
    assert [p.name for p in cache.iterdir() if p.suffix == ".casadi"] == [first.name] and not orphan.exists()
    assert compiled.compiled(vm, build).how == "cache"  # the kept entry still has its library
    compiled._prune(cache, keep=None)
    assert list(cache.iterdir()) == []


def test_where_the_cache_is(monkeypatch, tmp_path):
    """$SMC_VERIFY_CACHE, else $XDG_CACHE_HOME/smc-verify, else ~/.cache/smc-verify."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.delenv("SMC_VERIFY_CACHE", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    assert compiled.cache_dir() == tmp_path / "home" / ".cache" / "smc-verify" / "compiled"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compiled.cache_dir() == tmp_path / "xdg" / "smc-verify" / "compiled"
    monkeypatch.setenv("SMC_VERIFY_CACHE", str(tmp_path / "mine"))
    assert compiled.cache_dir() == tmp_path / "mine" / "compiled"


def test_the_switch(short, cache):
    """simulation.compile: "always" compiles the loop, "auto" (default) and "never" do not; any other value is
    refused naming the field; the spec's hash does not depend on it."""
    spec, loop = short
    assert spec.simulation.compile == "auto"
    specs = {m: parse_spec(SHORT + f'compile = "{m}"\n') for m in ("always", "never")}
    assert spec_sha256(specs["always"]) == spec_sha256(specs["never"]) == spec_sha256(spec)
    assert spec_to_dict(specs["never"])["simulation"]["compile"] == "never"
    assert "compile" not in spec_to_dict(spec)["simulation"]
    built = {m: ClosedLoop(s, loop.model, loop.ref, loop.law).compiled for m, s in {**specs, "auto": spec}.items()}
    assert built == {"always": True, "never": False, "auto": False}
    with pytest.raises(SpecError, match=r'^simulation\.compile = "fast": must be one of auto, always, never$'):
        parse_spec(SHORT + 'compile = "fast"\n')


@pytest.mark.slow
def test_a_three_link_arm_compiled_runs_as_the_virtual_machine(cache):
    """The 3-link example (gravity, payload, inertias, friction; 0.2 s): compiled (cold and from the cache) and
    virtual-machine runs agree to the last bit, and the campaign's lean run reuses the loop's compiled integrator."""
    from sim.campaign.fast import FastLoop
    from sim.cases import point_at
    from tests.test_campaign_nlink import ROOT as NROOT
    from tests.test_campaign_nlink import _short

    spec = parse_spec(_short(NROOT / "examples/nlink/arm3.toml", 0.2))
    ctx = context(spec_to_dict(spec), None, "componentwise", spec.trajectory[0].name, compile=False)
    vm = build_loop(ctx)[1]
    pt = point_at(spec, "x", [0.1, -0.1, 0.05, 0.1, 0.0, -0.1, 0.2, 0.0, 0.0, 0.0])
    ref = vm.simulate(pt, offset=[0.01, 0.0, -0.01])
    for how in ("compiled", "cache"):
        loop = ClosedLoop(spec, vm.model, vm.ref, vm.law, compile=True)
        assert {b.how for b in loop.builds.values()} == {how}
        _same_run(loop.simulate(pt, offset=[0.01, 0.0, -0.01]), ref)
    fast = FastLoop(loop)
    assert fast.integrator is loop.integrator and fast.compiled
    lean = fast.simulate(pt, offset=[0.01, 0.0, -0.01])
    assert all(np.array_equal(lean.arrays[k], ref.arrays[k]) for k in lean.arrays) and lean.INE == ref.INE
