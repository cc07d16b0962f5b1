"""Shared fixtures: the default spec and its bounds, computed once per test session."""

import pytest

from verify.bounds import compute_bounds
from verify.spec import default_spec


@pytest.fixture(scope="session")
def spec():
    return default_spec()


@pytest.fixture(scope="session")
def default_bounds(spec):
    return compute_bounds(spec)
