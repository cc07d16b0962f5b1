"""The n-link examples (examples/nlink/): each loads, says what its comments say, and the URDF imports to the
links of arm3.toml. They sit outside examples/*.toml, which CI gates with the 2-link engine."""

from pathlib import Path

import numpy as np
import pytest

from verify.chain import ChainModel
from verify.spec import load_spec, paper_class_violation
from verify.urdf import read_chain

HERE = Path(__file__).parent.parent / "examples" / "nlink"
EXAMPLES = {"arm3.toml": 3, "arm2_vertical.toml": 2, "arm4.toml": 4, "arm4_family.toml": 4}
MASS_UNCERTAINTY = {"arm4.toml": 0.05}  # a task envelope with CAD inertias; the others ±10 %


@pytest.mark.parametrize("name,n", EXAMPLES.items())
def test_example_loads_and_is_outside_the_paper_class(name, n):
    spec = load_spec(HERE / name)
    arm = spec.arm
    assert arm.n == n and arm.gravity == 9.81 and paper_class_violation(spec) is not None
    for k in arm.links:  # rod links: centre of mass at L/2, inertia m·L²/12 about it (to the digits written)
        assert k.r == pytest.approx(k.length / 2, rel=1e-15)
        assert k.inertia == pytest.approx(k.mass * k.length**2 / 12, rel=1e-10)
    assert spec.uncertainty.mass == (MASS_UNCERTAINTY.get(name, 0.1),) * n and len(spec.uncertainty.q) == n - 1
    # M(q) is positive definite where the bounds must hold (a sample: what a bound engine will need)
    model = ChainModel(arm)
    rng = np.random.default_rng(n)
    for _ in range(20):
        q = np.r_[0.0, [rng.uniform(lo, hi) for lo, hi in spec.uncertainty.q]]
        assert np.linalg.eigvalsh(np.array(model.M(q, model.pi_o))).min() > 0


def test_vertical_two_link_has_friction_and_disturbance():
    spec = load_spec(HERE / "arm2_vertical.toml")
    assert [k.viscous for k in spec.arm.links] == [0.5, 0.3] and [k.coulomb for k in spec.arm.links] == [0.2, 0.1]
    assert spec.uncertainty.friction == (0.2, 0.2) and spec.uncertainty.disturbance == (0.5, 0.2)
    assert paper_class_violation(spec).startswith("arm.gravity")


def test_payload_examples():
    assert load_spec(HERE / "arm3.toml").arm.payload.mass == 0.5
    assert load_spec(HERE / "arm4.toml").uncertainty.payload == 0.1


def test_arm4_family_is_the_benchmark_family_at_n4():
    """The refuted 4-link example CI gates on is bench/scale.py's family (its numbers in the README are that)."""
    import sys

    sys.path.insert(0, str(HERE.parent.parent / "bench"))
    from scale import family_spec

    spec, family = load_spec(HERE / "arm4_family.toml"), family_spec(4)
    assert spec.arm == family.arm and spec.uncertainty == family.uncertainty and spec.controller == family.controller


def test_urdf_example_imports_to_the_links_of_arm3():
    chain = read_chain(HERE / "arm3.urdf")
    spec = load_spec(HERE / "arm3.toml")
    assert chain.arm.links == spec.arm.links and chain.arm.gravity == spec.arm.gravity
    assert chain.q == spec.uncertainty.q and chain.joints == ("shoulder", "elbow", "wrist")


def test_examples_are_not_in_the_ci_gate_glob():
    gated = {p.name for p in (HERE.parent).glob("*.toml")}
    assert not gated & set(EXAMPLES)
