"""The closed-loop linear model, checked against JSBSim itself."""

import json
import math

import numpy as np
import pytest

from flightval.aircraft import Simulation
from flightval.linearize import (
    MODE_STATE_SHARE,
    RIGID_BODY_STATES,
    actuator_parameters,
    classify_modes,
    lateral_state_names,
    linearize,
)
from flightval.runfolder import load_model, save_model
from flightval.trim import apply_trim, trim

DEG = math.radians(1.0)


@pytest.fixture(scope="module")
def model_and_sim(spec, reference_trim):
    sim = Simulation(spec)
    return linearize(sim, reference_trim), sim


def test_bare_airframe_eigenvalues_match_jsbsim_fglinearization(model_and_sim, reference_trim):
    model, sim = model_and_sim
    ours = np.linalg.eigvals(model.subsystem(RIGID_BODY_STATES).A)
    apply_trim(sim, reference_trim)
    names, A_jsbsim = sim.jsbsim_airframe_linearization()
    assert sim.fdm.get_delta_t() == sim.dt_s  # FGLinearization's zero dt is undone
    theirs = np.linalg.eigvals(A_jsbsim)
    for lam in ours:
        nearest = theirs[np.argmin(np.abs(theirs - lam))]
        assert abs(nearest - lam) <= 0.02 * abs(lam) + 1e-6, (lam, nearest)
    # the set is not trivially matched: short period, Dutch roll and phugoid are all there
    assert np.sum(np.abs(ours.imag) > 1e-3) == 6


def test_each_actuator_shows_40_rad_s_and_zeta_0707(model_and_sim, spec):
    model, _ = model_and_sim
    for surface in spec.surfaces:
        wn, zeta = actuator_parameters(model, surface)
        assert wn == pytest.approx(40.0, rel=1e-6)
        assert zeta == pytest.approx(0.707, rel=1e-6)


def test_model_is_insensitive_to_the_perturbation_size(model_and_sim, reference_trim):
    model, sim = model_and_sim
    half = linearize(sim, reference_trim, step_scale=0.5)
    for big, small in ((model.A, half.A), (model.B, half.B), (model.C, half.C)):
        # each entry within 1e-6 of its row's largest, except for the rounding noise
        # (about 1e-15 / step) of entries that are structurally zero
        row_scale = np.abs(big).max(axis=1, keepdims=True)
        noise = 1e-11 * np.abs(big).max()
        assert np.all(np.abs(big - small) <= 1e-6 * row_scale + noise)


def test_gains_and_actuator_parameters_come_from_the_fcs_xml(spec, reference_trim, model_and_sim):
    model, _ = model_and_sim
    sim = Simulation(spec)
    sim.set("fcs/roll-loop/roll-angle-gain", 2 * sim.get("fcs/roll-loop/roll-angle-gain"))
    sim.set("fcs/rudder/natural-frequency-rad_s", 30.0)
    changed = linearize(sim, trim(spec, 2500.0, 67.0, sim))
    i, j = model.state_index("aileron_left_rate"), model.input_index("roll_angle")
    # the roll command reaches the aileron rate through wn^2 * Kphi
    assert changed.B[i, j] == pytest.approx(2 * model.B[i, j], rel=1e-6)
    assert model.B[i, j] == pytest.approx(40.0**2 * 0.70, rel=1e-6)
    assert actuator_parameters(changed, "rudder")[0] == pytest.approx(30.0, rel=1e-6)


def test_small_roll_doublet_linear_model_agrees_with_jsbsim(model_and_sim, reference_trim):
    model, sim = model_and_sim
    dt = sim.dt_s
    n = round(10.0 / dt)
    t = np.arange(n) * dt

    def ramp(t0):
        return np.clip((t - t0) / 0.1, 0.0, 1.0)

    # +2 deg on [1, 3) s, -2 deg on [3, 5) s, ramped over 0.1 s so that no actuator rate-limits
    roll_cmd = 2 * DEG * (ramp(1.0) - 2 * ramp(3.0) + ramp(5.0))
    discrete = model.discretize(dt, "zoh")
    u = np.zeros((n, len(model.inputs)))
    u[:, model.input_index("roll_angle")] = roll_cmd
    x = np.zeros(len(model.states))
    linear = np.empty((n, len(model.states)))
    for k in range(n):
        x = discrete.A @ x + discrete.B @ u[k]
        linear[k] = x
    apply_trim(sim, reference_trim)
    names = ["phi", "psi", "beta", "aileron_left_position", "aileron_right_position", "rudder_position",
             "aileron_left_rate", "rudder_rate"]
    flown = np.empty((n, len(names)))
    for k in range(n):
        sim.set_command("roll_angle", roll_cmd[k])
        sim.step()
        rb, fcs = sim.rigid_body(), sim.fcs_states()
        values = {"phi": rb.phi_rad, "psi": rb.psi_rad, "beta": sim.beta_rad(), **fcs}
        flown[k] = [values[name] - (reference_trim.fcs_states.get(name, 0.0)) for name in names]
    rate_limit = sim.get("fcs/aileron-left/rate-max-rad_s")
    assert np.abs(flown[:, names.index("aileron_left_rate")]).max() < rate_limit  # nothing saturates
    for name in ("phi", "psi", "beta"):
        lin, nl = linear[:, model.state_index(name)], flown[:, names.index(name)]
        assert np.abs(lin - nl).max() <= max(0.03 * np.abs(nl).max(), 0.05 * DEG), name
    for name in ("aileron_left_position", "aileron_right_position", "rudder_position"):
        lin, nl = linear[:, model.state_index(name)], flown[:, names.index(name)]
        assert np.abs(lin - nl).max() <= 0.03 * np.abs(nl).max(), name
    assert np.abs(flown[:, names.index("phi")]).max() > 1.8 * DEG  # the doublet did roll the aircraft


def test_lateral_subsystem_and_its_neglected_coupling(model_and_sim, spec):
    model, _ = model_and_sim
    lateral = model.subsystem(lateral_state_names(spec))
    assert lateral.state_names == ["beta", "p", "r", "phi", "psi", "roll_integrator", "lateral_integrator",
                                   "aileron_left_position", "aileron_left_rate", "aileron_right_position",
                                   "aileron_right_rate", "rudder_position", "rudder_rate"]
    assert 0.0 < lateral.notes["neglected_coupling"] < 1e-4
    i, j = model.state_index("p"), model.state_index("aileron_right_position")
    assert lateral.A[lateral.state_index("p"), lateral.state_index("aileron_right_position")] == model.A[i, j]


def test_discretizations(model_and_sim):
    model, _ = model_and_sim
    lateral = model.subsystem(["beta", "p", "r", "phi", "psi"])
    dt = 0.02
    euler, zoh = lateral.discretize(dt, "euler"), lateral.discretize(dt, "zoh")
    assert np.allclose(euler.A, np.eye(5) + dt * lateral.A)
    # zoh is exact: its eigenvalues are exp(lambda dt)
    expected = np.sort_complex(np.exp(np.linalg.eigvals(lateral.A) * dt))
    assert np.allclose(np.sort_complex(np.linalg.eigvals(zoh.A)), expected, atol=1e-12)
    assert zoh.dt_s == dt and zoh.discretization == "zoh"


def test_modes_are_named(model_and_sim):
    model, _ = model_and_sim
    modes = classify_modes(model)
    labels = [mode.label for mode in modes]
    assert sum("Dutch roll" in label for label in labels) == 2
    assert sum("short period" in label for label in labels) == 2
    assert sum("rudder actuator" in label for label in labels) == 2
    # the closed loop's one growing mode (+0.011 1/s) comes first, flagged, with the states it lives in: the
    # pitch attitude, alpha and the nz loop's integrator (nz is held, thrust fixed), little airspeed
    slow, *rest = modes
    assert slow.unstable and 0.005 < slow.eigenvalue.real < 0.02 and not any(mode.unstable for mode in rest)
    assert [name for name, _ in slow.states][:3] == ["theta", "alpha", "normal_integrator"]
    assert all(share >= MODE_STATE_SHARE for _, share in slow.states)
    dutch_roll = next(mode for mode in modes if mode.label == "Dutch roll")
    assert {"beta", "r"} <= {name for name, _ in dutch_roll.states}


def test_model_files_round_trip(model_and_sim, tmp_path):
    model, _ = model_and_sim
    save_model(model, tmp_path)
    again = load_model(tmp_path)
    assert np.array_equal(again.A, model.A) and again.states == model.states and again.trim == model.trim
    meta = json.loads((tmp_path / "linear_model.json").read_text())
    assert meta["versions"]["jsbsim"] and meta["trim"]["altitude_m"] == 2500.0
