"""Each builder of the transcription on its own, on toy problems; encoders from the registry; LTV models."""

import dataclasses
import itertools

import casadi as ca
import numpy as np
import pytest
from test_optimize import DEG, WN, ZETA, toy_problem

from flightval.actuator_logic import Limits, simulate
from flightval.cli import build_parser
from flightval.errors import FlightvalError
from flightval.logics import LOGICS
from flightval.logics.algorithm1 import mode_condition_violation, mode_successor
from flightval.logics.exact import EXACT, MARGINS
from flightval.options import SolverOptions
from flightval.problem import TimeVaryingModel
from flightval.scenario import load_scenario
from flightval.solve import solve
from flightval.transcription import ENCODERS, Encoder, register, transcribe, unregister
from flightval.transcription.big_m import encode_big_m
from flightval.transcription.bounds import state_bounds, state_columns
from flightval.transcription.dynamics import add_dynamics_rows, predictions
from flightval.transcription.layout import Layout
from flightval.transcription.logic import (
    add_logic_rows,
    allocate_logic,
    block_disjunctions,
    logic_actuators,
    trajectory_margins,
)
from flightval.transcription.rows import Rows
from flightval.transcription.tighten import add_position_step_rows

OPTIONS = SolverOptions(time_limit_s=60, mip_gap=1e-9)


@pytest.fixture(scope="module")
def toy():
    """A faulted (+-2 deg) and a healthy (+-20 deg) servo on one command; maximize y(tf)."""
    return toy_problem([("faulted", 2 * DEG), ("healthy", 20 * DEG)], samples=20, block=5)


def time_varying_toy(samples=30, block=1):
    """The toy with a servo whose natural frequency varies along the horizon and a disturbance c_k on
    the rate and on y: a genuinely time-varying model (per-sample Euler steps of the varying servo)."""
    base = toy_problem([("faulted", 2 * DEG), ("healthy", 20 * DEG)], samples=samples, block=block)
    dt, k = base.dt_s, np.arange(samples)
    A, B = np.repeat(base.model.A[None], samples, axis=0), np.repeat(base.model.B[None], samples, axis=0)
    wn = WN * (1.0 + 0.4 * np.sin(k / 4.0))
    for v in (1, 3):
        A[:, v, v - 1], A[:, v, v], B[:, v, 0] = -dt * wn**2, 1.0 - 2 * ZETA * wn * dt, dt * wn**2
    c = np.zeros((samples, len(base.model.states)))
    c[:, 1], c[:, 4] = dt * 3.0 * np.cos(k / 3.0), 1e-3 * dt
    return dataclasses.replace(base, time_varying=TimeVaryingModel(A, B, c))


def SWEEP(samples):
    """A command (rad) that drives the time-varying toy through every mode: free, rate limits and stops.

    Slower than sin(k/2), under which the faulted servo slews from one stop to the other at its rate limit
    in exactly five samples (4 deg at 0.8 deg per sample) and lands on the stop exactly: within the
    margin of both regions, a dead band with no mode (docs/design.md, "The margin δ")."""
    return 0.25 * np.sin(np.arange(samples) / 3.0)


def _z_of(layout, values):
    """A numeric z filled block by block: ``values`` maps a block name to the values of its symbol."""
    z = np.zeros(layout.size)
    for block in layout.blocks:
        if block.name in values:
            z[block.index] = values[block.name]
    return z


def _row_values(rows, layout, z):
    A, lower, upper = rows.matrix(layout.z)
    return A @ z[:layout.symbolic_size], lower, upper


def _fixed_command_solutions(problem, formulation, command, **options):
    """The trajectories of the MILP with the command fixed that minimize and maximize the sum of all states."""
    tr = transcribe(problem, formulation, **options)
    tr.col_lower[tr.u_index] = tr.col_upper[tr.u_index] = command
    c = np.zeros(len(tr.c))
    c[tr.x_index.ravel()] = 1.0
    found = []
    for sign in (1.0, -1.0):
        result = solve(dataclasses.replace(tr, c=sign * c, offset=0.0), "highspy", OPTIONS)
        assert result.status == "optimal", (formulation, options, result.message)
        found.append(tr.unpack(result.z)[0])
    return found


# --- layout -------------------------------------------------------------------

def test_layout_keeps_bounds_integrality_names_and_symbols_in_lockstep():
    layout = Layout()
    x = layout.add("x", (3, 4), lower=np.arange(12.0).reshape(3, 4), upper=100.0)
    d = layout.add("d", (2, 5), 0.0, 1.0, integer=True)
    y = layout.add_columns("copies", lower=-np.ones(6), upper=np.full(6, 2.0))
    assert layout.size == 12 + 10 + 6 and layout.symbolic_size == 22 and layout.z.numel() == 22
    assert len(layout.lower) == len(layout.upper) == len(layout.integer) == len(layout.names()) == layout.size
    # each entry's column holds that entry's bounds and name, and z at that column is that entry's symbol
    values = np.arange(layout.symbolic_size, dtype=float) * 1.5
    evaluate = ca.Function("blocks", [layout.z], [x.symbol, d.symbol])
    x_values, d_values = (np.array(v) for v in evaluate.call([values]))
    assert np.array_equal(x_values, values[x.index]) and np.array_equal(d_values, values[d.index])
    assert np.array_equal(layout.lower[x.index], np.arange(12.0).reshape(3, 4))
    assert layout.names()[x.index[2, 1]] == "x[2,1]" and layout.names()[d.index[1, 4]] == "d[1,4]"
    assert np.flatnonzero(layout.integer).tolist() == sorted(d.index.ravel().tolist())
    assert np.array_equal(y, np.arange(22, 28)) and np.all(layout.upper[y] == 2.0)
    with pytest.raises(FlightvalError, match="after columns without a symbol"):
        layout.add("late", (1, 1))
    with pytest.raises(FlightvalError, match=r"bounds of shape \(3,\) and \(\) do not fit block 'x' of shape"):
        Layout().add("x", (2, 2), lower=np.zeros(3))


def test_transcription_columns_come_from_the_layout(toy):
    tr = transcribe(toy, "mld-exact", encoding="hull")
    assert len(tr.c) == len(tr.col_lower) == len(tr.col_upper) == len(tr.integer) == tr.A.shape[1]
    binaries = sorted(i for groups in tr.d_index.values() for idx in groups.values() for i in idx.ravel())
    assert np.flatnonzero(tr.integer).tolist() == binaries
    lower, upper = state_columns(toy)
    assert np.array_equal(tr.col_lower[tr.x_index], lower.T) and np.array_equal(tr.col_upper[tr.x_index], upper.T)
    a = toy.simulated_actuators()[0]
    assert np.all(tr.col_upper[tr.aux_index[a.name]["rate_clip"]] == a.limits.rate_max)
    copies = tr.A.shape[1] - tr.stats["hull_copies"]
    assert copies == max(i for idx in tr.aux_index["healthy"].values() for i in idx) + 1


# --- dynamics -----------------------------------------------------------------

@pytest.mark.parametrize("time_varying", [False, True])
def test_dynamics_rows_hold_on_the_simulated_trajectory_and_nowhere_else(time_varying):
    problem = time_varying_toy() if time_varying else toy_problem([("servo", 10 * DEG)], samples=30)
    n, N = len(problem.model.states), problem.samples
    layout, rows = Layout(), Rows()
    X, U = layout.add("x", (n, N + 1)), layout.add("u", (1, N))
    predicted = predictions(X.symbol, U.symbol, 0, np.zeros(1), **problem.dynamics())
    add_dynamics_rows(rows, X.symbol, predicted, list(range(n)))
    command = 0.3 * np.sin(np.arange(N) / 3.0)
    A, B, c = problem.sample_models()
    trajectory, _ = simulate(A, B, problem.initial_vector(), problem.input_sequence(command), [], offset=c)
    values, lower, upper = _row_values(rows, layout, _z_of(layout, {"x": trajectory.T, "u": command}))
    assert np.array_equal(lower, upper) and len(values) == n * N  # equalities; c_k on the right-hand side
    assert np.abs(values - lower).max() < 1e-12
    trajectory[7, 1] += 1e-3  # one state off the model: its own row and the next sample's rows break
    values, _, _ = _row_values(rows, layout, _z_of(layout, {"x": trajectory.T, "u": command}))
    assert np.abs(values - lower).max() > 1e-4 and np.count_nonzero(np.abs(values - lower) > 1e-12) >= 2


def test_dynamics_take_the_model_one_way_or_the_other():
    problem = time_varying_toy()
    X, U = ca.SX.sym("x", 5, problem.samples + 1), ca.SX.sym("u", 1, problem.samples)
    with pytest.raises(FlightvalError, match="exactly one"):
        predictions(X, U, 0, np.zeros(1))
    with pytest.raises(FlightvalError, match="exactly one"):
        predictions(X, U, 0, np.zeros(1), lti=problem.model, ltv=problem.time_varying)
    with pytest.raises(FlightvalError, match=r"A has shape \(29, 5, 5\), expected \(30, 5, 5\)"):
        tv = problem.time_varying
        dataclasses.replace(problem, time_varying=TimeVaryingModel(tv.A[1:], tv.B, tv.c))


def test_a_time_varying_model_equal_at_every_sample_transcribes_as_the_time_invariant_one(toy):
    repeated = dataclasses.replace(toy, time_varying=TimeVaryingModel.repeated(toy.model, toy.samples))
    command = np.where(np.arange(toy.samples) < 10, 1.0, -1.0)
    assert np.array_equal(toy.simulate(command)[0], repeated.simulate(command)[0])
    for per_sample in (False, True):
        for ours, theirs in zip(state_bounds(toy, per_sample), state_bounds(repeated, per_sample)):
            assert np.allclose(ours, theirs, rtol=1e-12, atol=1e-15)
    for formulation, options in (("constraints", {}), ("mld-paper", {"valid_inequalities": True}),
                                 ("mld-exact", {"encoding": "hull"})):
        lti, ltv = transcribe(toy, formulation, **options), transcribe(repeated, formulation, **options)
        dynamics = lti.A.shape[0] - sum(v for k, v in lti.stats.items() if k in ("big_m_rows", "hull_rows"))
        assert lti.A.shape == ltv.A.shape and lti.stats.keys() == ltv.stats.keys()
        assert all(ltv.stats[k] == pytest.approx(v, rel=1e-12) if isinstance(v, float) else ltv.stats[k] == v
                   for k, v in lti.stats.items())
        assert (lti.A[:dynamics] != ltv.A[:dynamics]).nnz == 0  # the symbolic rows: identical
        assert abs(lti.A - ltv.A).max() <= 1e-12 * abs(lti.A).max()  # M and boxes from the bounds above
        for ours, theirs in ((lti.row_lower, ltv.row_lower), (lti.row_upper, ltv.row_upper),
                             (lti.col_lower, ltv.col_lower), (lti.col_upper, ltv.col_upper)):
            assert np.allclose(ours, theirs, rtol=1e-12, atol=1e-15)
        assert solve(ltv, "highspy", OPTIONS).objective == pytest.approx(solve(lti, "highspy", OPTIONS).objective,
                                                                         rel=1e-9)


def test_a_time_varying_model_gives_the_trajectory_of_its_own_simulation():
    """mld-exact on the time-varying toy, command fixed: one trajectory, the per-sample simulation's."""
    # 12 samples with a MILP of one block per sample: longer horizons take HiGHS tens of seconds
    command = np.array([0.3, 0.3, -0.3, -0.3, -0.3, -0.3, -0.3, 0.3, 0.3, 0.02, 0.02, 0.02])
    problem = time_varying_toy(samples=len(command))
    expected, modes = problem.simulate(command)
    assert {m for per in modes.values() for m in per} == {"free", "upper_rate", "lower_rate"}
    time_invariant, _ = simulate(problem.model.A, problem.model.B, problem.initial_vector(),
                                 problem.input_sequence(command), problem.simulated_actuators())
    assert np.abs(expected - time_invariant)[:, 3].max() > 0.05  # rad/s: the variation matters
    low, high = _fixed_command_solutions(problem, "mld-exact", command)
    assert np.abs(low - expected).max() < 1e-6 and np.abs(high - expected).max() < 1e-6


def test_algorithm_1_modes_replay_through_the_time_varying_model():
    """The MILP's own Algorithm 1 modes, replayed through the per-sample model, give its trajectory."""
    problem = time_varying_toy(samples=20, block=5)
    tr = transcribe(problem, "mld-paper")
    result = solve(tr, "highspy", OPTIONS)
    assert result.status == "optimal"
    X, U, modes = tr.unpack(result.z)
    assert {m for per in modes.values() for m in per["mode"]} - {"free"}
    replay, _ = problem.simulate(U, modes=modes, logic=tr.logic)
    assert np.abs(replay - X).max() < 1e-7


def test_time_varying_state_bounds_contain_every_simulated_trajectory():
    problem = time_varying_toy(samples=60)
    rng = np.random.default_rng(3)
    for per_sample in (True, False):
        lo, hi = state_bounds(problem, per_sample=per_sample)
        for _ in range(20):
            X, _ = problem.simulate(rng.choice([-1.0, 1.0], size=problem.samples))
            assert np.all(X >= lo - 1e-12) and np.all(X <= hi + 1e-12)


def test_mip_start_of_a_time_varying_model_satisfies_every_row():
    problem = time_varying_toy()
    command = SWEEP(problem.samples)
    tr = transcribe(problem, "mld-exact", encoding="hull")
    X, _ = problem.simulate(command)
    L = problem.block_samples
    block_modes = {}
    for a in problem.simulated_actuators():
        valid = tr.valid_modes_along(a, X, command)  # with the margins: the sweep passes within none of them
        block_modes[a.name] = {group: [next(m for m in reversed(modes) if m in valid[b * L][group])
                                       for b in range(problem.blocks)] for group, modes in EXACT.groups}
    z = tr.mip_start(X, command, block_modes)
    rows = tr.A @ z
    assert np.all(rows >= tr.row_lower - 1e-9) and np.all(rows <= tr.row_upper + 1e-9)
    assert np.all(z >= tr.col_lower - 1e-12) and np.all(z <= tr.col_upper + 1e-12)


def _predicted(problem, X, command, k, actuator):
    A, B, c = problem.sample_model(k)
    pred = A @ X[k] + B @ problem.input_sequence(command)[k] + c
    return pred[actuator.position_index], pred[actuator.rate_index]


# --- logic --------------------------------------------------------------------

@pytest.mark.parametrize("logic_name", ["algorithm1", "exact"])
def test_logic_rows_admit_one_mode_per_group_and_the_links(toy, logic_name):
    """Every 0/1 assignment of one block's binaries: the rows hold exactly for one mode per group
    whose combination respects ``only_with``."""
    logic = LOGICS.find(logic_name)
    problem = dataclasses.replace(toy, samples=5, block_samples=5)
    layout, rows = Layout(), Rows()
    variables = allocate_logic(layout, logic, problem.simulated_actuators()[:1], problem)
    add_logic_rows(rows, variables)
    A, lower, upper = rows.matrix(layout.z)
    name = problem.actuators[0].name
    columns = [(group, j) for group, modes in logic.groups for j in range(len(modes) - 1)]
    allowed = 0
    for bits in itertools.product((0.0, 1.0), repeat=len(columns)):
        z = np.zeros(layout.size)
        for (group, j), bit in zip(columns, bits):
            z[variables.binaries[name][group].index[0, j]] = bit
        values = A @ z
        holds = bool(np.all(values >= lower) and np.all(values <= upper))
        chosen = {group: [modes[j + 1] for (g, j), bit in zip(columns, bits) if g == group and bit]
                  for group, modes in logic.groups}
        one_each = all(len(m) <= 1 for m in chosen.values())
        mode = {group: (chosen[group] or [modes[0]])[0] for group, modes in logic.groups}
        linked = all(mode[g] != m or mode[o] in ok for (g, m), (o, ok) in logic.only_with)
        assert holds == (one_each and linked), mode
        allowed += holds
    # exact: 4 x 4 x 5 combinations, less those with an unused clip outside a stop (12 + 12 - 3)
    assert allowed == {"algorithm1": 5, "exact": 80 - 21}[logic_name]


def test_block_disjunctions_hold_exactly_in_the_simulators_modes():
    """On a simulated trajectory of the exact rule, the disjuncts of each unblocked sample that hold are the
    modes ``valid_modes`` finds there."""
    problem = time_varying_toy()
    logic, actuators = EXACT, logic_actuators(problem, EXACT)
    n, N = len(problem.model.states), problem.samples
    layout = Layout()
    X, U = layout.add("x", (n, N + 1)), layout.add("u", (1, N))
    variables = allocate_logic(layout, logic, actuators, problem)
    predicted = predictions(X.symbol, U.symbol, 0, np.zeros(1), **problem.dynamics())
    disjunctions = block_disjunctions(variables, X.symbol, predicted, problem, MARGINS)
    assert len(disjunctions) == len(actuators) * len(logic.groups) * problem.blocks
    command = SWEEP(N)
    trajectory, taken = problem.simulate(command)
    values = {"x": trajectory.T, "u": command}
    for a in actuators:
        for clip in logic.aux:
            values[f"{clip.name}_{a.name}"] = [clip.value(*_predicted(problem, trajectory, command, k, a), a.limits)
                                               for k in range(N)]
        # the stop binaries of the simulated modes: a stop's margin at the next block depends on them
        stops = np.zeros((N, len(dict(logic.groups)["stop"]) - 1))
        for k, mode in enumerate(taken[a.name]):
            if mode in ("lower_position", "upper_position"):
                stops[k, ["lower_position", "upper_position"].index(mode) + 2] = 1.0
        values[f"d_{a.name}_stop"] = stops
    assert {m for per in taken.values() for m in per} >= {"lower_position", "upper_position"}
    z = _z_of(layout, values)
    labels, expressions = [], []
    for disjunction in disjunctions:
        for d in disjunction.disjuncts:
            labels += [(disjunction.name, d.mode, "<=")] * len(d.inequalities)
            labels += [(disjunction.name, d.mode, "==")] * len(d.equalities)
            expressions += list(d.inequalities) + list(d.equalities)
    values = np.array(ca.Function("e", [layout.z], [ca.vertcat(*expressions)])(z)).ravel()
    holding = {(d.name, m.mode): True for d in disjunctions for m in d.disjuncts}
    for (name, mode, kind), value in zip(labels, values):
        if (value > 1e-9) if kind == "<=" else (abs(value) > 1e-9):
            holding[name, mode] = False
    unlinked = dataclasses.replace(logic, only_with=())  # the links are rows of their own, not disjuncts
    resting = 0
    for a in actuators:
        margins = trajectory_margins(problem, a, trajectory, MARGINS)
        resting += sum(m.resting != (0.0, 0.0) for m in margins)
        for k in range(N):
            valid = unlinked.valid_modes(*_predicted(problem, trajectory, command, k, a), a.limits,
                                         margins=margins[k])
            for group, _ in logic.groups:
                name = f"{a.name}.{group}[block {k}]"
                assert [mode for mode in dict(logic.groups)[group] if holding[name, mode]] == valid[group], name
                assert valid[group], (name, "the sweep passes through no dead band")
    assert resting > 0  # the sweep rests on a stop, where p~ is pinned and the stop's margin on it is waived


def _servo_point(p0, v0, u):
    """One servo (+-10 deg, +-40 deg/s), one sample from (p0, v0) under command u: the problem and (p~, v~)."""
    problem = toy_problem([("servo", 10 * DEG)], samples=1, block=1)
    problem = dataclasses.replace(problem, initial_state={"servo_position": p0, "servo_rate": v0})
    x = problem.model.A @ problem.initial_vector() + problem.model.B @ np.array([u])
    return problem, (x[0], x[1])


#: (p0 rad, v0 rad/s, command rad): inside and free; beyond the upper rate; on the upper stop pushing;
#: just above the lower stop falling fast with the spring pulling back (Algorithm 1's dead end)
POINTS = [(0.0, 0.1, 0.01), (0.0, 0.5, 1.0), (10 * DEG, 0.0, 0.5), (-10 * DEG + 0.002, -40 * DEG, 0.0)]


@pytest.mark.parametrize("encoding", sorted(ENCODERS))
def test_each_encoder_admits_exactly_the_modes_the_logic_allows(encoding):
    for p0, v0, u in POINTS:
        problem, (p_pred, v_pred) = _servo_point(p0, v0, u)
        limits = problem.actuators[0].limits
        for logic_name, formulation in (("algorithm1", "mld-paper"), ("exact", "mld-exact")):
            logic = LOGICS.find(logic_name)
            tr = transcribe(problem, formulation, encoding=encoding)
            tr.col_lower[tr.u_index] = tr.col_upper[tr.u_index] = u
            admitted = set()
            for combination in itertools.product(*(modes for _, modes in logic.groups)):
                fixed = tr.fixed_modes({"servo": {g: [m] for (g, _), m in zip(logic.groups, combination)}})
                if solve(fixed, "highspy", OPTIONS).status == "optimal":
                    admitted.add(combination)
            assert admitted == _allowed(logic_name, p_pred, v_pred, limits), (p0, v0, u, logic_name)


def _allowed(logic_name, p_pred, v_pred, limits):
    """The modes the logic allows at (p~, v~): Algorithm 1's whose condition holds and whose successor lies
    in the physical box; for the exact rule, its one successor's modes, linked by ``only_with``."""
    if logic_name == "algorithm1":
        return {(m,) for m in LOGICS.find("algorithm1").groups[0][1]
                if mode_condition_violation(m, p_pred, v_pred, limits) == 0.0
                and _inside(mode_successor(m, p_pred, v_pred, limits), limits)}
    valid = EXACT.valid_modes(p_pred, v_pred, limits)
    names = [g for g, _ in EXACT.groups]
    return {c for c in itertools.product(*(valid[g] for g in names))
            if all(c[names.index(g)] != m or c[names.index(o)] in ok for (g, m), (o, ok) in EXACT.only_with)}


def _inside(successor, limits):
    p, v = successor
    return limits.position_min <= p <= limits.position_max and limits.rate_min <= v <= limits.rate_max


def test_the_chosen_points_are_what_they_claim():
    limits = Limits(-10 * DEG, 10 * DEG, -40 * DEG, 40 * DEG)
    (_, free), (_, fast), (_, stop), (_, dead) = (_servo_point(*point) for point in POINTS)
    assert _allowed("algorithm1", *free, limits) == {("free",)}
    assert _allowed("algorithm1", *fast, limits) == {("upper_rate",)}
    assert _allowed("algorithm1", *stop, limits) == {("upper_position",), ("upper_rate",)}  # two successors
    assert _allowed("algorithm1", *dead, limits) == set() and len(_allowed("exact", *dead, limits)) == 1


# --- valid inequalities -------------------------------------------------------

def _algorithm1_trajectory(problem, command, rng):
    """A trajectory of Algorithm 1 under ``command``: at each sample a random mode among those it allows
    (the ill-posed choices included); None at a sample where it allows none."""
    inputs, X = problem.input_sequence(command), [problem.initial_vector()]
    for k in range(problem.samples):
        x = problem.model.A @ X[-1] + problem.model.B @ inputs[k]
        for a in problem.simulated_actuators():
            allowed = sorted(_allowed("algorithm1", x[a.position_index], x[a.rate_index], a.limits))
            if not allowed:
                return None
            mode = allowed[rng.integers(len(allowed))][0]
            x[a.position_index], x[a.rate_index] = mode_successor(mode, x[a.position_index], x[a.rate_index],
                                                                  a.limits)
        X.append(x)
    return np.array(X)


def test_valid_inequalities_cut_no_trajectory_of_either_logic(toy):
    n, N = len(toy.model.states), toy.samples
    layout, rows = Layout(), Rows()
    X = layout.add("x", (n, N + 1))
    added = add_position_step_rows(rows, toy, toy.simulated_actuators(), X.symbol)
    assert added == 2 * 2 * N
    rng = np.random.default_rng(5)
    commands = [rng.uniform(0.05, 0.5) * np.sin(np.arange(N) * rng.uniform(0.2, 1.0) + rng.uniform(0.0, 6.0))
                for _ in range(30)] + [rng.choice([-1.0, 1.0], size=N) for _ in range(10)]
    exact = [toy.simulate(command)[0] for command in commands]
    algorithm1 = [t for t in (_algorithm1_trajectory(toy, command, rng) for command in commands) if t is not None]
    assert len(algorithm1) >= 8  # 11 of 40 here; the others reach a state Algorithm 1 has no mode for
    worst = -np.inf
    for trajectory in exact + algorithm1:
        values, _, upper = _row_values(rows, layout, _z_of(layout, {"x": trajectory.T}))
        assert np.all(values <= upper + 1e-12)
        worst = max(worst, (values - upper).max())
    assert worst > -1e-9  # tight: a surface slewing at its rate limit meets them


def test_valid_inequalities_need_a_position_row_of_the_form_p_plus_dt_v():
    """Where p~ is not p + dt v (another position row, or an offset on it) the step bound does not follow."""
    problem = toy_problem([("servo", 10 * DEG)])
    X = ca.SX.sym("x", 3, problem.samples + 1)
    assert add_position_step_rows(Rows(), problem, problem.simulated_actuators(), X) == 2 * problem.samples
    A = problem.model.A.copy()
    A[0, 0] = 0.999
    skewed = dataclasses.replace(problem, model=dataclasses.replace(problem.model, A=A))
    assert add_position_step_rows(Rows(), skewed, skewed.simulated_actuators(), X) == 0
    tv = TimeVaryingModel.repeated(problem.model, problem.samples)
    tv.c[7, 0] = 1e-3  # one sample's offset on the position
    offset = dataclasses.replace(problem, time_varying=tv)
    assert add_position_step_rows(Rows(), offset, offset.simulated_actuators(), X) == 0


# --- encoders -----------------------------------------------------------------

@pytest.mark.parametrize("formulation", ["mld-paper", "mld-exact"])
def test_every_registered_encoder_gives_the_same_integral_optimum(toy, formulation):
    optima = {name: solve(transcribe(toy, formulation, encoding=name), "highspy", OPTIONS) for name in ENCODERS}
    assert {r.status for r in optima.values()} == {"optimal"}
    reference = optima["big-m"].objective
    assert all(r.objective == pytest.approx(reference, rel=1e-6) for r in optima.values()), optima
    assert reference < solve(transcribe(toy, "constraints"), "highspy", OPTIONS).objective - 1.0


@pytest.fixture
def doubled_big_m():
    """Big-M with every M doubled, defined and registered in this test only (and unregistered after it)."""
    def doubled(disjunctions, given):
        return encode_big_m(disjunctions, dataclasses.replace(given, m_scale=2.0 * given.m_scale))

    yield register(Encoder("big-m-doubled", doubled))
    unregister("big-m-doubled")


def test_an_encoder_registered_here_works_end_to_end(toy, doubled_big_m, tmp_path):
    plain, twice = transcribe(toy, "mld-paper"), transcribe(toy, "mld-paper", encoding="big-m-doubled")
    # the encoder's own default: one bound per state, as big-M's for Algorithm 1
    assert twice.stats["encoding"] == "big-m-doubled" and twice.stats["bounds"] == "global"
    assert twice.stats["big_m_max"] == pytest.approx(2.0 * plain.stats["big_m_max"], rel=1e-12)
    assert twice.A.shape == plain.A.shape and abs(twice.A - plain.A).max() > 1.0
    assert solve(twice, "highspy", OPTIONS).objective == pytest.approx(solve(plain, "highspy", OPTIONS).objective,
                                                                      rel=1e-6)
    # a scenario may name it, and reads back with it; the command line offers it
    text = load_scenario().to_toml().replace('encoding = "big-m"', 'encoding = "big-m-doubled"')
    (tmp_path / "doubled.toml").write_text(text)
    scenario = load_scenario(tmp_path / "doubled.toml")
    assert scenario.solver.encoding == "big-m-doubled"
    (line,) = [line for line in scenario.to_toml().splitlines() if line.startswith("encoding =")]
    assert "big-m-doubled" in line.split("#")[1]  # the written file's comment lists it among the choices
    assert build_parser().parse_args(["optimize", "--encoding", "big-m-doubled"]).encoding == "big-m-doubled"
    with pytest.raises(FlightvalError, match="unknown encoding 'big-m-tripled'.*big-m-doubled"):
        transcribe(toy, "mld-paper", encoding="big-m-tripled")


def test_an_unregistered_encoder_is_no_choice_anywhere(toy):
    register(Encoder("short-lived", encode_big_m))
    unregister("short-lived")
    assert "short-lived" not in ENCODERS
    with pytest.raises(FlightvalError, match="unknown encoding 'short-lived'"):
        transcribe(toy, "mld-paper", encoding="short-lived")
    with pytest.raises(SystemExit):
        build_parser().parse_args(["optimize", "--encoding", "short-lived"])
