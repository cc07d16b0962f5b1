"""The checker of chain certificates: its own arb model against Pinocchio, exact coverage, and the re-proof that
rejects a lowered bound without --rederive."""

import copy
import dataclasses
import json

import numpy as np
import pytest
from flint import arb, ctx
from test_chain_pinocchio import crba, pinocchio_model, random_arm

from verify import check, checkchain
from verify.armball import ChainArm
from verify.certificate import seal
from verify.pipeline import certify_chain
from verify.schema import schema_errors
from verify.spec import load_spec


def ball_arm(arm) -> ChainArm:
    return ChainArm(arm.lengths, [k.r for k in arm.links], arm.masses, [k.inertia for k in arm.links],
                    arm.payload.mass)


def mids(A, n):
    return np.array([[float(A[i, j].mid()) for j in range(n)] for i in range(n)])


# ----------------------------------------------------------------------------------------------------------------
# the checker's model
# ----------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_ball_model_agrees_with_pinocchio_at_random_points_and_parameters(n):
    rng = np.random.default_rng(900 + n)
    ctx.prec = 96
    for _ in range(3):
        arm = random_arm(rng, n)
        ours = ball_arm(arm)
        pi = np.array(ours.nominal) * rng.uniform(0.7, 1.3, 2 * n + 1)  # perturbed parameters, same geometry
        model, data = pinocchio_model(arm, pi)
        for _ in range(4):
            q = rng.uniform(-np.pi, np.pi, n)
            M = ours.mass_matrix([arb(float(v)) for v in q], pi.tolist())
            ref = crba(model, data, q)
            assert np.max(np.abs(mids(M, n) - ref)) <= 1e-10 * max(1.0, np.max(np.abs(ref)))


def test_gram_form_is_the_jacobian_product_and_derivatives_match_differences():
    rng = np.random.default_rng(7)
    ctx.prec = 96
    arm = ball_arm(random_arm(rng, 4))
    q = rng.uniform(-3, 3, 4)
    qa = [arb(float(v)) for v in q]
    Y, dY = arm.basis(qa[1:], derivatives=True)
    for i in range(4):  # Y of m_i is J_ciᵀJ_ci with the Jacobian written column by column
        J = arm.jacobian(qa, i, arm.r[i])
        assert np.allclose(mids(Y[i], 4), mids(J.transpose() * J, 4), atol=1e-14)
    J = arm.jacobian(qa, 3, arm.L[3])
    assert np.allclose(mids(Y[-1], 4), mids(J.transpose() * J, 4), atol=1e-14)
    h = 1e-6
    for v in range(3):
        up, dn = q.copy(), q.copy()
        up[v + 1] += h
        dn[v + 1] -= h
        Yu, _ = arm.basis([arb(float(x)) for x in up[1:]])
        Yd, _ = arm.basis([arb(float(x)) for x in dn[1:]])
        for k in range(len(Y)):
            fd = (mids(Yu[k], 4) - mids(Yd[k], 4)) / (2 * h)
            assert np.allclose(fd, mids(dY[v][k], 4), atol=1e-7)


def test_box_enclosures_contain_every_sampled_value():
    """Property: over a random box, the checker's uppers are ≥ |F| at random points of the box (float model)."""
    rng = np.random.default_rng(11)
    ctx.prec = 96
    arm = ball_arm(random_arm(rng, 3))
    kept = list(range(7))
    ev = checkchain.BoxEvaluator(arm, kept)
    for _ in range(5):
        qc = rng.uniform(-3, 3, 2)
        w = rng.uniform(0.005, 0.05, 2)
        r = 0.05 * np.array(arm.nominal)
        res = ev.uppers((qc - w).tolist(), (qc + w).tolist(), (-r).tolist(), r.tolist())
        assert res is not None  # M proved invertible over so small a box
        up, _ = res
        for _ in range(30):
            q = qc + rng.uniform(-1, 1, 2) * w
            dpi = rng.uniform(-1, 1, 7) * r
            vals = ev.point([arb(float(v)) for v in q], [arb(float(v)) for v in dpi])
            for name in check.MATRIX_BOUNDS:
                v = np.abs(mids(vals[name], 3))
                u = np.array([[float(x) for x in row] for row in up[name]])
                assert np.all(v <= u * (1 + 1e-12))


# ----------------------------------------------------------------------------------------------------------------
# coverage
# ----------------------------------------------------------------------------------------------------------------
def random_partition(rng, lo, hi, splits):
    boxes = [(np.array(lo, float), np.array(hi, float))]
    for _ in range(splits):
        k = rng.integers(len(boxes))
        a, b = boxes.pop(k)
        d = rng.integers(a.size)
        cut = 0.5 * a[d] + 0.5 * b[d]
        a_hi, b_lo = b.copy(), a.copy()
        a_hi[d], b_lo[d] = cut, cut
        boxes += [(a, a_hi), (b_lo, b)]
    return np.array([x for x, _ in boxes]), np.array([y for _, y in boxes])


def uncovered_point(rng, lo, hi, root_lo, root_hi, samples=4000):
    pts = root_lo + rng.uniform(0, 1, (samples, root_lo.size)) * (root_hi - root_lo)
    inside = np.all((lo[None] <= pts[:, None]) & (pts[:, None] <= hi[None]), axis=2).any(axis=1)
    return bool(np.any(~inside))


def test_coverage_of_binary_partitions_and_of_partitions_with_a_box_removed():
    rng = np.random.default_rng(3)
    root_lo, root_hi = np.array([-np.pi, -0.3, -0.1]), np.array([np.pi, 0.3, 0.1])
    for _ in range(10):
        lo, hi = random_partition(rng, root_lo, root_hi, 60)
        assert checkchain.covers(lo, hi, root_lo, root_hi) == (True, "")
        k = rng.integers(lo.shape[0])
        lo_, hi_ = np.delete(lo, k, axis=0), np.delete(hi, k, axis=0)
        ok, why = checkchain.covers(lo_, hi_, root_lo, root_hi)
        assert not ok and why
        # the removed box leaves points that no box covers (a sampled cross-check of the exact answer)
        assert uncovered_point(rng, lo_, hi_, lo[k], hi[k])


def test_coverage_rejects_a_shrunk_box_and_accepts_overlap():
    lo = np.array([[0.0, 0.0], [0.5, 0.0]])
    hi = np.array([[0.5, 1.0], [1.0, 1.0]])
    root = (np.array([0.0, 0.0]), np.array([1.0, 1.0]))
    assert checkchain.covers(lo, hi, *root)[0]
    shrunk = hi.copy()
    shrunk[0, 0] = np.nextafter(0.5, 0.0)  # a gap one ulp wide
    assert not checkchain.covers(lo, shrunk, *root)[0]
    extra_lo, extra_hi = np.vstack([lo, [0.2, 0.2]]), np.vstack([hi, [0.4, 0.4]])  # a redundant box
    assert checkchain.covers(extra_lo, extra_hi, *root)[0]
    grown = hi.copy()
    grown[0, 0] = 0.7  # covered, but no plane splits it: not a binary partition, so not recognised
    assert checkchain.covers(lo, grown, *root)[0] is False
    small_root = (np.array([0.0, 0.0]), np.array([1.0, np.nextafter(1.0, 2.0)]))  # region larger than the boxes
    assert not checkchain.covers(lo, hi, *small_root)[0]


# ----------------------------------------------------------------------------------------------------------------
# certificates
# ----------------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def chain_doc():
    spec = load_spec("examples/nlink/arm2_vertical.toml")
    spec = dataclasses.replace(spec, bounds=dataclasses.replace(spec.bounds, max_boxes=256))
    return certify_chain(spec, with_max_uncertainty=False)


def forged(doc, name, i, j, value):
    """The certificate with one upper lowered to ``value``, its box uppers clipped to match, re-sealed."""
    d = copy.deepcopy(doc)
    b = d["bounds"][name]
    b["upper"][i][j] = value
    b["gap"][i][j] = value - b["lower"][i][j]
    for box in d["proof"]["partition"]["upper"][name]:
        box[i][j] = min(box[i][j], value)
    if name == "M_inv":
        d["gains"]["M_inv_upper"] = b["upper"]
    return seal({k: v for k, v in d.items() if k != "sha256"})


def test_honest_chain_certificate_is_re_proved(chain_doc, tmp_path, capsys):
    assert schema_errors(chain_doc) == []
    failures, info = checkchain.examine(chain_doc)
    assert failures == []
    assert info["boxes"] == len(chain_doc["proof"]["partition"]["q"]) and info["reproved"] == info["entries"] == 16
    path = tmp_path / "cert.json"
    path.write_text(json.dumps(chain_doc))
    assert check.main([str(path), "--json"]) == 0
    answer = json.loads(capsys.readouterr().out)
    assert answer["status"] == "valid" and answer["reproof"]["reproved"] == 16
    assert any("re-proved in arb" in c for c in answer["checked"])
    assert check.main([str(path)]) == 0
    assert "16 of 16 upper bounds re-proved" in capsys.readouterr().out


@pytest.mark.parametrize("name", ["delta_G", "M_inv"])
def test_lowered_upper_bound_is_rejected_without_rederive(chain_doc, name):
    lower = chain_doc["bounds"][name]["lower"][1][1]
    doc = forged(chain_doc, name, 1, 1, lower * (1 + 1e-9))
    assert schema_errors(doc) == [] and doc["sha256"] != chain_doc["sha256"]
    failures, info = checkchain.examine(doc)
    assert any(f.startswith(f"bounds.{name}[1][1]:") and ("not re-proved" in f or "refuted" in f) for f in failures)
    assert info["reproved"] == 15


def targets_entries(targets):
    return [(name, i, j) for name, m in targets.items() for i in range(len(m)) for j in range(len(m))]


def test_bounds_below_values_in_the_box_are_refuted_at_a_point(chain_doc):
    """reprove() with every target at half the attained value: every entry fails, and those of M⁻¹ (large at
    the centre of any box) are refuted at a piece's centre, a point where arb proves the value above the target
    (ΔG vanishes at δπ = 0: its entries may be left unproved instead, when the bisection runs out first)."""
    ctx.prec = checkchain.PRECISION_BITS
    arm = ChainArm.from_spec(chain_doc["spec"])
    kept = [arm.names.index(x) for x in chain_doc["box"]["parameters"]["names"]]
    ev = checkchain.BoxEvaluator(arm, kept)
    part = chain_doc["proof"]["partition"]
    targets = {name: (0.5 * np.asarray(chain_doc["bounds"][name]["lower"])).tolist() for name in check.MATRIX_BOUNDS}
    # in the order examine() uses: the boxes holding a witness first (M⁻¹ is large there)
    q, pi = np.asarray(part["q"], dtype=float), np.asarray(part["delta_pi"], dtype=float)
    box_upper = {name: np.asarray(part["upper"][name], dtype=float) for name in check.MATRIX_BOUNDS}
    boxes = [(int(b), ([a for a, _ in part["q"][b]], [h for _, h in part["q"][b]], [a for a, _ in part["delta_pi"][b]],
                       [h for _, h in part["delta_pi"][b]]))
             for b in checkchain._order(chain_doc, q, pi, box_upper, targets)]
    res = checkchain.reprove(ev, boxes, targets, inside=lambda z: True)
    assert set(res["refuted"]) | set(res["unproved"]) == set(targets_entries(targets))
    assert {("M_inv", i, j) for i in range(2) for j in range(2)} <= set(res["refuted"])
    for (name, i, j), (_, z) in res["refuted"].items():
        d = len(chain_doc["box"]["q"])
        value = ev.point([arb(v) for v in z[:d]], [arb(v) for v in z[d:]])[name][i, j]
        assert abs(value) > arb(targets[name][i][j])


def test_mirrored_partition_needs_a_symmetric_box(chain_doc):
    """The shipped arm has q2 ∈ [−π, π]: the engine bounds q2 ≥ 0 only (M(−q) = M(q)) and says so; the checker
    accepts that (the honest certificate is re-proved above) but not for a box that is not symmetric, and not
    without the flag (the half alone does not cover the box)."""
    assert chain_doc["proof"]["partition"]["mirror"] is True
    assert min(q[0][0] for q in chain_doc["proof"]["partition"]["q"]) == 0.0
    d = copy.deepcopy(chain_doc)
    del d["proof"]["partition"]["mirror"]
    failures, _ = checkchain.examine(seal({k: v for k, v in d.items() if k != "sha256"}))
    assert any("does not cover the box" in f for f in failures)
    d = copy.deepcopy(chain_doc)
    d["box"]["q"][0][1] = 3.0  # an asymmetric range in the spec and the box alike
    d["spec"]["uncertainty"]["q2"][1] = 3.0
    d["spec_sha256"] = check._spec_hash(d["spec"])
    failures, _ = checkchain.examine(seal({k: v for k, v in d.items() if k != "sha256"}))
    assert any("mirror needs a symmetric box.q" in f for f in failures)


def test_removed_partition_box_is_rejected(chain_doc):
    d = copy.deepcopy(chain_doc)
    part = d["proof"]["partition"]
    for key in ("q", "delta_pi", "rho"):
        del part[key][3]
    for key in part["upper"]:
        del part["upper"][key][3]
    d["proof"]["boxes"] -= 1
    failures, _ = checkchain.examine(seal({k: v for k, v in d.items() if k != "sha256"}))
    assert any("does not cover the box" in f for f in failures)


def test_box_upper_above_the_certificate_and_witness_outside_are_rejected(chain_doc):
    d = copy.deepcopy(chain_doc)
    d["proof"]["partition"]["upper"]["M_inv"][0][0][0] = 2 * d["bounds"]["M_inv"]["upper"][0][0]
    w = d["bounds"]["delta_G"]["witness"][0][0]
    w[1] = 1.5 * d["box"]["parameters"]["radius"][0]
    failures, _ = checkchain.examine(seal({k: v for k, v in d.items() if k != "sha256"}))
    assert any("proof.partition.upper.M_inv" in f for f in failures)
    assert any("bounds.delta_G[0][0]: witness" in f and "outside" in f for f in failures)


def test_edited_box_and_hash_are_rejected(chain_doc):
    d = copy.deepcopy(chain_doc)
    d["box"]["parameters"]["radius"][0] *= 0.5  # a smaller box than the spec's
    failures, _ = checkchain.examine(seal({k: v for k, v in d.items() if k != "sha256"}))
    assert any("box.parameters.radius[0]" in f for f in failures)
    d = copy.deepcopy(chain_doc)
    d["verdict"] = "certified" if chain_doc["verdict"] != "certified" else "undecided"
    failures, _ = checkchain.examine(d)
    assert any("sha256" in f for f in failures)


def test_schema_accepts_chain_layout_and_rejects_malformed(chain_doc):
    assert schema_errors(chain_doc) == []
    d = copy.deepcopy(chain_doc)
    del d["proof"]
    assert any("proof" in e for e in schema_errors(d))
    d = copy.deepcopy(chain_doc)
    d["bounds"]["M_inv"]["upper"] = [[1.0]]
    assert any("bounds/M_inv/upper" in e for e in schema_errors(d))
    d = copy.deepcopy(chain_doc)
    d["xi"]["paper"] = d["xi"]["product"]
    assert schema_errors(d)
    d = copy.deepcopy(chain_doc)
    del d["model"]  # then it must be a two-link certificate, which it is not
    assert schema_errors(d)


@pytest.mark.slow
def test_shipped_example_at_2000_boxes_is_re_proved():
    spec = load_spec("examples/nlink/arm2_vertical.toml")
    spec = dataclasses.replace(spec, bounds=dataclasses.replace(spec.bounds, max_boxes=2000))
    failures, info = checkchain.examine(certify_chain(spec, with_max_uncertainty=False))
    assert failures == [] and info["boxes"] == 2000 and info["reproved"] == 16


@pytest.mark.slow
def test_rederive_confirms_an_honest_chain_certificate(chain_doc, tmp_path, capsys):
    path = tmp_path / "cert.json"
    path.write_text(json.dumps(chain_doc))
    assert check.main([str(path), "--rederive", "--json"]) == 0
    assert "bounds re-derived (the producer's engine)" in json.loads(capsys.readouterr().out)["checked"]


def test_a_zero_parameter_with_relative_uncertainty_is_left_out_by_both(tmp_path):
    """Link 2 without rotational inertia but ±10 % on inertias: I2 has radius 0, so neither side keeps it."""
    text = open("examples/nlink/arm2_vertical.toml", encoding="utf-8").read()
    text = text.replace("inertia = 0.08", "inertia = 0.0") + "\n[bounds]\nmax_boxes = 128\n"
    path = tmp_path / "arm.toml"
    path.write_text(text)
    doc = certify_chain(load_spec(path), with_max_uncertainty=False)
    assert "I2" not in doc["box"]["parameters"]["names"]
    failures, info = checkchain.examine(doc)
    assert failures == [] and info["reproved"] == 16
