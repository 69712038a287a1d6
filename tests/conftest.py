import pytest

from flightval.aircraft import Simulation, load_spec
from flightval.trim import apply_trim, trim

from toy_problems import faulted_toy, lp_optimum_of


@pytest.fixture(scope="session")
def spec():
    return load_spec("twin_turboprop")


@pytest.fixture(scope="session")
def reference_trim(spec):
    return trim(spec, 2500.0, 67.0)


@pytest.fixture
def trimmed_sim(spec, reference_trim):
    """A fresh JSBSim instance at the reference trim."""
    sim = Simulation(spec)
    apply_trim(sim, reference_trim)
    return sim


@pytest.fixture(scope="module")
def faulted():
    """The toy problem with a jammed aileron (tests/toy_problems.py), one per test module."""
    return faulted_toy()


@pytest.fixture(scope="module")
def faulted_lp_optimum(faulted):
    """The ``constraints`` optimum of :func:`faulted`: (states, control)."""
    return lp_optimum_of(faulted)
