"""The robust margin's search (verify.margin.scaling_margin) with the probes replaced by a known answer: whatever
the start, the claimed margin is a certified probe, the scale above it is the smallest one probed that is not, the
bracket is closed to tol, and a start near the margin needs fewer probes than the plain search from 1."""

import math

import numpy as np
import pytest

from verify import margin
from verify.spec import load_spec

SPEC = load_spec("examples/nlink/arm3.toml")  # masses and inertias ±10 %: scales up to 10 are allowed


def _fake(monkeypatch, certified_below: float, refuted_above: float):
    """Probes that certify s < certified_below, refute s > refuted_above, are undecided between."""
    calls = []

    def probe_with_proof(spec, formulation, s):
        calls.append(s)
        if s < certified_below:
            return "certified", {"upper": [[s]], "x": [1.0]}
        return ("refuted" if s > refuted_above else "undecided"), None

    monkeypatch.setattr(margin, "probe_with_proof", probe_with_proof)
    return calls


@pytest.mark.parametrize("start", [None, 0.05, 0.3, 1.2, 1.44, 1.47, 1.6, 3.0, 9.0])
@pytest.mark.parametrize("true", [(1.45, 1.45), (1.45, 1.9), (0.16, 0.19), (0.02, 0.02)])
def test_the_bracket_closes_around_the_margin_from_any_start(monkeypatch, start, true):
    calls = _fake(monkeypatch, *true)
    tol = 0.05
    out = margin.scaling_margin(SPEC, "product", tol=tol, start=start)
    probed = {float(k): v for k, v in out["probes"].items()}
    assert len(probed) == len(calls)  # every probe recorded, none repeated
    certified = [s for s, v in probed.items() if v == "certified"]
    not_certified = [s for s, v in probed.items() if v != "certified"]
    assert out["margin"] == (max(certified) if certified else 0.0)
    assert out["above"] == min(not_certified)
    assert out["above_status"] == probed[out["above"]]
    assert 0 < out["above"] - out["margin"] <= tol * (1 + 1e-9)
    assert out["margin"] < true[0] <= out["above"] or math.isclose(out["margin"], 0.0)
    if out["margin"] > 0:
        assert out["proof"]["upper"] == [[out["margin"]]]  # the proof of the margin probe itself
    else:
        assert "proof" not in out


def test_a_good_start_saves_probes(monkeypatch):
    counts = {}
    for start in (None, 1.46):
        calls = _fake(monkeypatch, 1.45, 1.9)
        margin.scaling_margin(SPEC, "product", tol=0.05, start=start)
        counts[start] = len(calls)
    assert counts[1.46] == 2 < counts[None]


def test_the_hint_is_where_the_attained_values_times_the_looseness_reach_tau():
    """hint: κ·ρ(L(s)) = τ with L(s) the values at the witnesses with δπ scaled by s (checked by evaluating them
    again) and κ = ρ(B̄)/ρ(L(1)); a looser bound guesses lower; an infinite bound gives no guess."""
    from types import SimpleNamespace

    from verify.chain import inertia_basis
    from verify.enclose import point_values

    basis = inertia_basis(SPEC.arm, SPEC.uncertainty)
    n, rng = SPEC.arm.n, np.random.default_rng(3)
    q = np.array(SPEC.uncertainty.q)
    W = np.hstack([rng.uniform(q[:, 0], q[:, 1], (n * n, n - 1)),
                   rng.choice([-1.0, 1.0], (n * n, len(basis.pi_radius))) * basis.pi_radius])
    idx = np.arange(n * n)

    def L(s):
        v = point_values(basis, W[:, :n - 1], s * W[:, n - 1:])["delta_G_M_o"]
        return np.abs(v[idx, idx // n, idx % n]).reshape(n, n)

    rho = lambda A: float(np.max(np.abs(np.linalg.eigvals(A))))  # noqa: E731
    entries = [[SimpleNamespace(witness=W[i * n + j]) for j in range(n)] for i in range(n)]
    guesses = []
    s_max = margin._largest_scale(SPEC) * (1 - 1e-9)  # the payload's ±20 %: 5
    bound = SimpleNamespace(upper=L(1.0), lower=L(1.0), entries=entries)
    assert rho(L(s_max)) < 0.99 and margin.hint(SPEC, "product", bound, 0.99) == s_max  # never reached: the end
    for kappa in (1.5, 2.0, 3.0):
        bound = SimpleNamespace(upper=kappa * L(1.0), lower=L(1.0), entries=entries)
        s = margin.hint(SPEC, "product", bound, 0.99)
        with np.errstate(all="ignore"):  # just above s, M may be singular (a mass at zero): ρ = inf, also ≥ τ
            above = kappa * rho(L(s * (1 + 1e-12)))
        assert kappa * rho(L(s)) < 0.99 <= above or np.isnan(above), (s, kappa)
        guesses.append(s)
    assert guesses[0] > guesses[1] > guesses[2] > 0
    bound = SimpleNamespace(upper=np.full((n, n), np.inf), lower=L(1.0), entries=entries)
    assert margin.hint(SPEC, "product", bound, 0.99) is None
