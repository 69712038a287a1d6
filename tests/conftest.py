import signal
import tempfile

import pytest

from flightval.aircraft import Simulation, load_spec
from flightval.trim import apply_trim, trim

from toy_problems import faulted_toy, lp_optimum_of


@pytest.fixture(scope="session", autouse=True)
def ctrl_c_as_a_terminal_sends_it():
    """A suite started in the background (``cmd &`` in a script, nohup) inherits SIGINT ignored, and so does
    every flightval it starts, which keeps an ignored signal ignored: the Ctrl-C tests need it delivered."""
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        yield
        return
    signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.fixture(scope="session", autouse=True)
def system_temporary_folder(tmp_path_factory):
    """The system's temporary folder, fresh for the session; it fails the session if anything is left in it.

    Every run, test, sweep case and solve, stopped or not, is to clean up
    after itself (issue 21, item 3): flightval's own temporary folders, and
    Dask's scratch space, live under TMPDIR, which subprocesses inherit.
    """
    folder = tmp_path_factory.mktemp("system-tmp")  # pytest's own basetemp stays where it was
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("TMPDIR", str(folder))
        patch.setattr(tempfile, "tempdir", str(folder))
        yield folder
    left = sorted(path.name for path in folder.iterdir())
    assert not left, f"left in the temporary folder {folder}: {', '.join(left)}"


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
