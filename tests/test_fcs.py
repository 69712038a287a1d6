"""The FCS in JSBSim: saturating second-order actuators and the tuned inner loops.

Actuator tests hold the airframe still (``forces/hold-down``) and make the
roll loop a pure gain, so the aileron command is exactly the roll command.
"""

import math

import numpy as np
import pytest

DEG = math.radians(1.0)


def _pure_gain_roll_loop(sim):
    sim.set("forces/hold-down", 1)
    sim.set("fcs/roll-loop/roll-angle-gain", 1.0)
    sim.set("fcs/roll-loop/integral-gain-1_s", 0.0)
    sim.set("fcs/roll-loop/roll-rate-gain-s", 0.0)


def _record(sim, seconds, surfaces=("aileron_left", "aileron_right")):
    frames = round(seconds / sim.dt_s)
    out = {f"{s}_{q}": np.empty(frames) for s in surfaces for q in ("position", "rate")}
    t = np.empty(frames)
    for k in range(frames):
        sim.step()
        t[k] = sim.time_s
        states = sim.fcs_states()
        for key in out:
            out[key][k] = states[key]
    return t, out


def _limits(sim, surface):
    s = sim.spec.surfaces[surface]
    return (sim.get(s.prop("position-min-rad")), sim.get(s.prop("position-max-rad")),
            sim.get(s.prop("rate-min-rad_s")), sim.get(s.prop("rate-max-rad_s")))


def test_large_step_slews_at_rate_limit_stops_at_position_limit_and_recovers(trimmed_sim):
    sim = trimmed_sim
    _pure_gain_roll_loop(sim)
    pos_min, pos_max, rate_min, rate_max = _limits(sim, "aileron_right")
    assert (pos_max, rate_max) == pytest.approx((20 * DEG, 40 * DEG))

    sim.set_command("roll_angle", 60 * DEG)
    _, up = _record(sim, 1.0)
    pos, rate = up["aileron_right_position"], up["aileron_right_rate"]
    slewing = (pos > 2 * DEG) & (pos < 18 * DEG)
    assert slewing.sum() > 300  # 16 deg at 40 deg/s is 0.4 s
    assert np.all(rate[slewing] == pytest.approx(rate_max, rel=1e-12))
    # the position moves at exactly the rate limit while slewing
    assert np.diff(pos)[slewing[1:] & slewing[:-1]] == pytest.approx(rate_max * sim.dt_s, rel=1e-9)
    assert pos.max() == pytest.approx(pos_max, abs=1e-15)
    stopped = pos == pos_max
    assert stopped[-100:].all() and np.all(rate[stopped] == 0.0)

    sim.set_command("roll_angle", -60 * DEG)
    _, down = _record(sim, 1.5)
    pos, rate = down["aileron_right_position"], down["aileron_right_rate"]
    assert pos[0] < pos_max  # leaves the stop at once
    assert rate.min() == pytest.approx(rate_min, rel=1e-12)
    assert pos[-1] == pytest.approx(pos_min, abs=1e-15) and rate[-1] == 0.0


def test_fault_limits_left_aileron_to_two_degrees_while_right_reaches_twenty(trimmed_sim):
    sim = trimmed_sim
    _pure_gain_roll_loop(sim)
    sim.set_surface_limits("aileron_left", position_min_rad=-2 * DEG, position_max_rad=2 * DEG,
                           rate_min_rad_s=-40 * DEG, rate_max_rad_s=40 * DEG)
    sim.set_command("roll_angle", 45 * DEG)
    _, up = _record(sim, 1.0)
    sim.set_command("roll_angle", -45 * DEG)
    _, down = _record(sim, 1.5)
    left = np.concatenate([up["aileron_left_position"], down["aileron_left_position"]])
    right = np.concatenate([up["aileron_right_position"], down["aileron_right_position"]])
    assert np.abs(left).max() == pytest.approx(2 * DEG, abs=1e-15)
    assert right.max() == pytest.approx(20 * DEG, abs=1e-15)
    assert right.min() == pytest.approx(-20 * DEG, abs=1e-15)


def test_small_step_matches_the_analytic_second_order_response(trimmed_sim):
    sim = trimmed_sim
    _pure_gain_roll_loop(sim)
    surface = sim.spec.surfaces["aileron_left"]
    wn = sim.get(surface.prop("natural-frequency-rad_s"))
    zeta = sim.get(surface.prop("damping-ratio"))
    assert (wn, zeta) == pytest.approx((40.0, 0.707))
    step = 1.0 * DEG
    sim.set_command("roll_angle", step)
    t, out = _record(sim, 0.5)
    # the command is sampled in the first frame, so the response starts one frame before t
    elapsed = t - t[0] + sim.dt_s
    wd, sigma = wn * math.sqrt(1 - zeta**2), zeta * wn
    analytic = step * (1 - np.exp(-sigma * elapsed) * (np.cos(wd * elapsed) + sigma / wd * np.sin(wd * elapsed)))
    error = np.abs(out["aileron_left_position"] - analytic).max()
    assert error < 0.02 * step
    # nothing saturated: the response overshoots as a zeta = 0.707 servo does (4.3 %)
    assert out["aileron_left_position"].max() / step - 1 == pytest.approx(
        math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), abs=1e-3)


def test_ten_degree_roll_step_meets_the_tuning_targets(trimmed_sim):
    sim = trimmed_sim
    sim.set_command("roll_angle", 10 * DEG)
    phi, beta, t = [], [], []
    for _ in range(1000):
        sim.step(10)
        t.append(sim.time_s)
        phi.append(sim.rigid_body().phi_rad)
        beta.append(sim.beta_rad())
    phi, beta, t = np.array(phi), np.array(beta), np.array(t)
    t95 = t[np.argmax(phi >= 0.95 * 10 * DEG)]
    assert t95 <= 3.0
    assert phi.max() <= 1.10 * 10 * DEG
    assert np.abs(beta).max() <= 1.0 * DEG
    # the integrator brings the bank angle back towards the command (slowly: 10.5 deg at 10 s)
    assert phi[-1] == pytest.approx(10 * DEG, abs=1.0 * DEG)


def test_fcs_states_are_settable_and_held_by_run_ic(trimmed_sim):
    sim = trimmed_sim
    sim.set_fcs_states({"rudder_position": 3 * DEG, "rudder_rate": -0.1, "roll_integrator": 0.01})
    sim.fdm.run_ic()
    states = sim.fcs_states()
    assert states["rudder_position"] == pytest.approx(3 * DEG, abs=1e-15)
    assert states["rudder_rate"] == pytest.approx(-0.1, abs=1e-15)
    assert states["roll_integrator"] == pytest.approx(0.01, abs=1e-15)
    d = sim.fcs_derivatives()
    assert d["rudder_position"] == pytest.approx(-0.1)
    cmd = sim.get("fcs/rudder/cmd-rad")
    assert d["rudder_rate"] == pytest.approx(40.0**2 * (cmd - 3 * DEG) - 2 * 0.707 * 40.0 * -0.1)
