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


@pytest.fixture(scope="session", autouse=True)
def _compiled_cache(tmp_path_factory):
    """Compiled CasADi functions (sim.compiled) go to a cache of this session, not the user's."""
    patch = pytest.MonkeyPatch()
    patch.setenv("SMC_VERIFY_CACHE", str(tmp_path_factory.mktemp("smc-verify-cache")))
    yield
    patch.undo()


@pytest.fixture(scope="session")
def spec():
    return default_spec()


@pytest.fixture(scope="session")
def default_bounds(spec):
    return compute_bounds(spec)
