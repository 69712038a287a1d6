import signal
import tempfile

import pytest
from toy_problems import faulted_toy, lp_optimum_of

from flightval.aircraft import Simulation, load_spec
from flightval.scenario import load_scenario
from flightval.trim import apply_trim, trim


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


@pytest.fixture(scope="module")
def short_scenario(request, tmp_path_factory):
    """The reference scenario with the test module's ``SHORT`` overrides (keywords of
    :meth:`~flightval.scenario.Scenario.with_overrides`) as a scenario file, one per module."""
    path = tmp_path_factory.mktemp("scenario") / "short.toml"
    path.write_text(load_scenario().with_overrides(**request.module.SHORT).to_toml())
    return path


def _objective_scenario(folder, state: str, sense: str):
    """The reference scenario over 1 s (50 samples, blocks of 5), no terminal condition, the objective ``sense``
    ``state``(tf), written into ``folder``; returns its path."""
    text = load_scenario().with_overrides(final_time_s=1.0, samples=50, binary_block_samples=5).to_toml()
    for condition in ("phi_deg = 0.0", "p_deg_s = 0.0", "r_deg_s = 0.0"):
        assert condition in text
        text = text.replace(condition, "")
    # without terminal conditions the reference's [terminal_tolerance] has nothing to be the tolerance of
    tolerance = "\n[terminal_tolerance]\nphi_deg = 1.0\np_deg_s = 1.0\nr_deg_s = 1.0\n"
    assert tolerance in text
    text = text.replace(tolerance, "\n")
    text = text.replace('sense = "minimize"', f'sense = "{sense}"', 1).replace('state = "psi"', f'state = "{state}"', 1)
    path = folder / f"{sense}-{state}.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="session")
def objective_scenario():
    """:func:`_objective_scenario`: (folder, state, sense) -> the path of a short scenario with that objective."""
    return _objective_scenario
