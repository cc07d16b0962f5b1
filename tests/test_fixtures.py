"""The documents that stand in for a certificate in the tests follow the certificate schema, and the synthetic
ones are refused by the checker (so no test can pass them off as results)."""

from __future__ import annotations

import certdoc
import pytest
from report_fixture import fixture_certificate
from sim_fixture import gains_certificate

from verify.check import check_certificate
from verify.schema import schema_errors
from verify.spec import default_spec


@pytest.mark.parametrize("verdict", ["certified", "not_certified"])
def test_report_fixture_follows_the_schema(verdict):
    doc = fixture_certificate(verdict)
    assert schema_errors(doc) == []
    assert check_certificate(doc)  # made-up numbers: the checker finds them out


@pytest.mark.parametrize("formulation", ["paper", "product"])
def test_sim_fixture_follows_the_schema(formulation):
    doc = gains_certificate(default_spec(), formulation=formulation)
    assert schema_errors(doc) == []
    assert doc["gains"]["formulations"][formulation]["feasible"] is True
    assert check_certificate(doc)


def test_schema_catches_a_broken_fixture():
    doc = fixture_certificate()
    del doc["xi"]["product"]["conditions"]
    assert any("conditions" in e for e in schema_errors(doc))
    doc = fixture_certificate()
    doc["max_uncertainty"]["product"]["undecided_at"] = ["frontier[2]", "uniform"]
    assert schema_errors(doc) == []
    doc["max_uncertainty"]["product"]["undecided_at"] = ["frontier"]  # which point is not said
    assert any("undecided_at" in e for e in schema_errors(doc))


@pytest.mark.slow
def test_certdoc_documents_follow_the_schema_and_pass_the_checker():
    for doc in (certdoc.document(), certdoc.document_with_maxima()):
        assert schema_errors(doc) == []
        assert check_certificate(doc) == []
