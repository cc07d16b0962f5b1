"""Shared fixtures: the default spec and its bounds, computed once per test session."""

import os

import pytest
from hypothesis import settings

from verify.bounds import compute_bounds
from verify.spec import default_spec

# CI gates on the suite: there the examples are derandomized (the same every run); locally they vary.
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture(scope="session")
def spec():
    return default_spec()


@pytest.fixture(scope="session")
def default_bounds(spec):
    return compute_bounds(spec)
