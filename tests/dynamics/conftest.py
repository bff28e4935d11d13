"""Float64 for the dynamics checks, scoped to this directory's tests (global x64 is left alone)."""

import jax
import pytest


@pytest.fixture(autouse=True)
def _x64():
    with jax.enable_x64(True):
        yield
