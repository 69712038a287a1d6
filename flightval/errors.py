"""The one exception type a user sees: a one-line message, no traceback."""


class FlightvalError(Exception):
    """A problem the user can act on: bad input, a failed trim, an infeasible problem.

    The CLI prints ``str(error)`` on one line to stderr and exits non-zero.
    """
