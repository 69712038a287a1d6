"""A third saturation logic, defined in this file only, runs end to end through the public registries.

The logic is a position-only saturation: a surface is free while its
prediction lies within its position and rate limits, and rests on a stop
beyond a position limit (moving into it); its rate must never saturate. It
is registered in ``flightval.logics.LOGICS`` with a formulation naming it in
``flightval.formulations.FORMULATIONS``, and unregistered after the module:
nothing outside this file knows it, yet the transcription, the cuts, the
heuristic, the search, the run folder and the figures take it.
"""

import dataclasses
import math

import numpy as np
import pytest

from flightval.actuator_logic import Disjunct, Logic, ModeSequences
from flightval.budget import Budget
from flightval.formulations import FORMULATIONS, LOGIC_SATURATION, Formulation, choices, expand
from flightval.heuristic import POINT_TOLERANCE, carried_pattern, pattern_search, row_violation, solution_block_modes
from flightval.logics import LOGICS
from flightval.optimize import run_optimize
from flightval.options import SolverOptions
from flightval.runfolder import read_run
from flightval.scenario import load_scenario
from flightval.search import guide_transcription, search
from flightval.solve import solve
from flightval.transcription import transcribe
from flightval.transcription.cuts import mode_sequence_rows
from flightval.transcription.dynamics import numeric_predictions

GROUP, MODES = "travel", ("free", "lower_stop", "upper_stop")
#: Its modes as the exact rule names them, and back (a rate mode has no counterpart: free).
AS_RULE = {"free": "free", "lower_stop": "lower_position", "upper_stop": "upper_position"}
FROM_RULE = {rule: mode for mode, rule in AS_RULE.items()}
NAME, LOGIC_NAME = "mld-position", "position-only"
OPTIONS = SolverOptions(time_limit_s=60, mip_gap=1e-9)


def _disjunctions(p_pred, v_pred, p_next, v_next, aux, limits, margins):
    lo, hi = limits.position_min, limits.position_max
    return [[Disjunct("free", [lo - p_pred, p_pred - hi, limits.rate_min - v_pred, v_pred - limits.rate_max],
                      [p_next - p_pred, v_next - v_pred]),
             Disjunct("lower_stop", [p_pred - lo, v_pred], [p_next - lo, v_next]),
             Disjunct("upper_stop", [hi - p_pred, -v_pred], [p_next - hi, v_next])]]


def _successor(modes, p_pred, v_pred, limits):
    return {"free": (p_pred, v_pred), "lower_stop": (limits.position_min, 0.0),
            "upper_stop": (limits.position_max, 0.0)}[modes[GROUP]]


POSITION_ONLY = Logic(
    LOGIC_NAME, ((GROUP, MODES),), aux=(), disjunctions=_disjunctions, successor=_successor,
    rule_mode=lambda modes: AS_RULE[modes[GROUP]],
    from_rule_modes=lambda names: {GROUP: [FROM_RULE.get(name, "free") for name in names]},
    complement_fits_within_limits=True,
    # off a stop, p~ is on the limit: the surface stays there or is free, never at the other stop
    mode_sequences=ModeSequences(stop=(GROUP, "lower_stop", "upper_stop"), after_lower=(None,), after_upper=(None,)))


@pytest.fixture(scope="module", autouse=True)
def registered():
    """The logic and its formulation registered for this module only."""
    LOGICS.register(POSITION_ONLY)
    FORMULATIONS.register(Formulation(NAME, "MLD, position stops only (MILP)", LOGIC_NAME, "tab:purple"))
    yield
    FORMULATIONS.unregister(NAME)
    LOGICS.unregister(LOGIC_NAME)


def _conditions_held(problem, X, U, modes):
    """Per logic actuator, the worst violation of its mode's conditions and successor over the samples."""
    predicted = numeric_predictions(problem, X, problem.input_sequence(U))
    worst = {}
    for a in problem.simulated_actuators():
        if a.name not in modes:
            continue
        violations = []
        for k, mode in enumerate(modes[a.name][GROUP]):
            (disjuncts,) = _disjunctions(predicted[k, a.position_index], predicted[k, a.rate_index],
                                         X[k + 1, a.position_index], X[k + 1, a.rate_index], {}, a.limits, None)
            (held,) = [d for d in disjuncts if d.mode == mode]
            violations += [max(e, 0.0) for e in held.inequalities] + [abs(e) for e in held.equalities]
        worst[a.name] = max(violations)
    return worst


def test_a_registered_formulation_is_a_choice_until_it_is_unregistered():
    assert NAME in choices() and expand(["all"])[-1] == NAME and expand(["both"]) == ["constraints", "mld-paper"]
    FORMULATIONS.register(Formulation("mld-position-twice", "again", LOGIC_NAME, "tab:olive"))
    assert "mld-position-twice" in expand(["all"])
    FORMULATIONS.unregister("mld-position-twice")
    assert "mld-position-twice" not in choices() and "mld-position-twice" not in expand(["all"])


def test_its_milp_lets_the_faulted_servo_rest_on_its_stop_and_replays_through_its_own_successor(faulted):
    tr = transcribe(faulted, NAME)
    assert tr.stats["logic"] == LOGIC_NAME and "margin_position_rad" not in tr.stats
    # one group of three modes: two binaries per block, per servo
    assert tr.stats["binaries"] == 2 * faulted.blocks * 2
    result = solve(tr, "highspy", OPTIONS)
    lp = solve(transcribe(faulted, "constraints"), "highspy", OPTIONS)
    assert result.status == "optimal"
    # the stop frees the shared command: the healthy servo goes on working (y(tf) maximized)
    assert result.objective < lp.objective - 1.0
    X, U, modes = tr.unpack(result.z)
    assert "upper_stop" in modes["faulted"][GROUP] and set(modes["healthy"][GROUP]) == {"free"}
    replay, _ = faulted.simulate(U, modes=modes, logic=POSITION_ONLY)
    assert np.abs(replay - X).max() < 1e-9
    assert max(_conditions_held(faulted, X, U, modes).values()) < 1e-7
    # the cuts it declares hold at its optimum: after a stop, the stop or free, in each later block
    A, lower, upper, counts = mode_sequence_rows(tr)
    assert counts == {"leaving_stop": 2 * 2 * (faulted.blocks - 1), "travel": 0}
    rows = A @ result.z
    assert np.all(rows >= lower - 1e-9) and np.all(rows <= upper + 1e-9)


def test_an_algorithm_1_point_carries_into_it_by_the_rules_names(faulted):
    paper, own = transcribe(faulted, "mld-paper"), transcribe(faulted, NAME)
    point = solve(paper, "highspy", OPTIONS)
    paper_modes = solution_block_modes(paper, point.z)
    carried = carried_pattern(paper, point.z, own)
    for name in ("faulted", "healthy"):
        assert carried[name][GROUP] == [FROM_RULE.get(m, "free") for m in paper_modes[name]["mode"]]
    assert "upper_stop" in carried["faulted"][GROUP]
    # Algorithm 1's optimum rests the faulted servo on its stop with no rate mode: the same optimum here
    again = solve(own.fixed_modes(carried), "highspy", OPTIONS)
    assert again.status == "optimal" and again.objective == pytest.approx(point.objective, rel=1e-9)


def test_the_heuristic_and_the_search_complete_it_from_algorithm_1s_guide(faulted, faulted_lp_optimum):
    tr = transcribe(faulted, NAME)
    optimum = solve(tr, "highspy", OPTIONS).objective
    found = pattern_search(tr, faulted_lp_optimum[1], Budget(30.0), options=OPTIONS)
    assert found.best is not None and row_violation(tr, found.best.z) <= POINT_TOLERANCE
    assert found.best.objective >= optimum - 1e-9
    budget = Budget(30.0)
    searched = search(faulted, NAME, OPTIONS, budget, lp_optimum=faulted_lp_optimum)
    assert searched.heuristic["guide"] == "mld-paper" and searched.heuristic["guide_logic"] == ["faulted"]
    assert "native search" in [g.phase for g in budget.grants]  # the guide's points carried over, then searched
    assert searched.heuristic["best_deg"] is not None and searched.heuristic["best_deg"] >= optimum - 1e-9
    assert searched.solve.objective == pytest.approx(optimum, rel=1e-6)
    X, U, modes = searched.transcription.unpack(searched.solve.z)
    replay, _ = faulted.simulate(U, modes=modes, logic=POSITION_ONLY)
    assert np.abs(replay - X).max() < 1e-9


def test_a_formulation_may_name_itself_as_its_guide(faulted, faulted_lp_optimum):
    FORMULATIONS.register(dataclasses.replace(FORMULATIONS.find(NAME), name="mld-position-self",
                                              guide="mld-position-self"))
    try:
        tr = transcribe(faulted, "mld-position-self")
        guide, logic = guide_transcription(tr, faulted_lp_optimum[0])
    finally:
        FORMULATIONS.unregister("mld-position-self")
    assert guide.formulation == "mld-position-self" and guide.logic is POSITION_ONLY
    assert logic == ["faulted"] and guide.stats["logic_actuators"] == ["faulted"]


def test_an_optimize_run_writes_its_columns_and_figures(tmp_path):
    scenario = load_scenario().with_overrides(final_time_s=1.0, samples=50, time_limit_s=10.0)
    run = run_optimize(scenario, ["constraints", NAME], out=tmp_path, progress=False)
    folder = read_run(run.run_dir)
    assert folder.solved == ("constraints", NAME)
    entry = folder.summary["formulations"][NAME]
    assert entry["size"]["logic"] == LOGIC_NAME and entry["checks"]["mode_replay_max_deviation"] < 1e-9
    assert entry["objective_deg"] <= folder.summary["formulations"]["constraints"]["objective_deg"] + 1e-9
    history = folder.time_history(NAME)
    logic = [name for name, a in scenario.actuators.items() if a.saturation == LOGIC_SATURATION]
    # one group: the column is the actuator's name alone
    assert sorted(history.modes) == sorted(logic)
    left = scenario.actuators["aileron_left"]
    modes, position = history.modes["aileron_left"], history["aileron_left_position"]
    stops = [k for k, mode in enumerate(modes[:-1]) if mode != "free"]
    assert stops and set(modes) <= set(MODES)
    for k in stops:  # the sample after a stop mode rests on that stop
        limit = left.position_min_rad if modes[k] == "lower_stop" else left.position_max_rad
        assert position[k + 1] == pytest.approx(limit, abs=1e-9)
        assert history["aileron_left_rate"][k + 1] == pytest.approx(0.0, abs=1e-9)
    # while the faulted aileron rests on its stop, the right one travels beyond it
    assert history["aileron_right_position"].min() < left.position_min_rad - math.radians(1.0)
    for stem in ("optimal_attitude", "optimal_actuators"):
        assert (run.run_dir / f"{stem}.png").stat().st_size > 10_000 and (run.run_dir / f"{stem}.pdf").is_file()
