"""Small problems with known structure for the solver tests: servos sharing one command."""

import math

import numpy as np

from flightval.actuator_logic import Limits
from flightval.linearize import LinearModel, Signal
from flightval.problem import ActuatorSpec, OptimalControlProblem

DEG = math.radians(1.0)
WN, ZETA = 40.0, 0.707


def toy_problem(surfaces, samples=20, block=2, terminal=None):
    """Servos (wn = 40 rad/s, zeta = 0.707) sharing one command u, driving y' = sum of positions; max y(tf).

    ``surfaces`` lists (name, position limit in rad); every rate limit is 40 deg/s.
    """
    names = [s[0] for s in surfaces]
    n = 2 * len(names) + 1
    A, B = np.zeros((n, n)), np.zeros((n, 1))
    for i in range(len(names)):
        p, v = 2 * i, 2 * i + 1
        A[p, v] = 1.0
        A[v, p], A[v, v], B[v, 0] = -WN**2, -2 * ZETA * WN, WN**2
        A[n - 1, p] = 1.0
    states = tuple(Signal(f"{name}_{q}", unit)
                   for name in names for q, unit in (("position", "rad"), ("rate", "rad/s")))
    model = LinearModel(A, B, np.eye(n), np.zeros((n, 1)), states + (Signal("y", "rad s"),),
                        (Signal("u", "rad"),), tuple(Signal(s.name, s.unit) for s in states) + (Signal("y", "rad s"),))
    actuators = tuple(ActuatorSpec(name, f"{name}_position", f"{name}_rate",
                                   Limits(-limit, limit, -40 * DEG, 40 * DEG), "mld") for name, limit in surfaces)
    return OptimalControlProblem(model.discretize(0.02, "euler"), samples, block, "u", (-1.0, 1.0), {},
                                 terminal or {}, "y", "maximize", actuators)


def faulted_toy():
    """A servo limited to +-2 deg beside a healthy one at +-20 deg, 20 samples in blocks of 5."""
    return toy_problem([("faulted", 2 * DEG), ("healthy", 20 * DEG)], samples=20, block=5)


class ManualClock:
    """A clock that moves only when told to (a Budget's, in tests)."""

    def __init__(self, now_s: float = 100.0):
        self.now_s = now_s

    def __call__(self):
        return self.now_s


def lp_optimum_of(problem):
    """The ``constraints`` optimum of ``problem``: (states, control), deviations (SI)."""
    from flightval.options import SolverOptions
    from flightval.solve import solve
    from flightval.transcription import transcribe

    tr = transcribe(problem, "constraints")
    X, U, _ = tr.unpack(solve(tr, "highspy", SolverOptions(time_limit_s=60)).z)
    return X, U
