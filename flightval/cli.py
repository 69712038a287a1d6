"""Command line: ``python -m flightval trim|...``.

Each subcommand runs one stage of the pipeline and prints a table, or with
``--json`` one JSON object on stdout. Errors the user can act on print one
line on stderr and exit with status 1 (2 for malformed arguments).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from flightval import __version__
from flightval.aircraft import load_spec
from flightval.errors import FlightvalError
from flightval.trim import trim

DEFAULT_AIRCRAFT = "twin_turboprop"


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line."""

    def error(self, message: str):  # noqa: D102 - argparse's signature
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _add_aircraft_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--aircraft", default=DEFAULT_AIRCRAFT,
                        help=f"aircraft folder name (default: {DEFAULT_AIRCRAFT})")
    parser.add_argument("--aircraft-dir", default=None,
                        help="folder that holds aircraft (default: $FLIGHTVAL_AIRCRAFT_DIR or the shipped aircraft/)")


def _print_json(data: dict) -> None:
    json.dump(data, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def _cmd_trim(args: argparse.Namespace) -> int:
    spec = load_spec(args.aircraft, args.aircraft_dir)
    point = trim(spec, args.altitude_m, args.airspeed_mps)
    if args.json:
        _print_json(point.to_dict())
        return 0
    deg = math.degrees
    rows = [
        ("angle of attack", f"{deg(point.alpha_rad):9.4f} deg"),
        ("pitch attitude", f"{deg(point.theta_rad):9.4f} deg"),
        ("throttle", f"{point.throttle:9.4f}"),
        *((f"{name.replace('_', ' ')}", f"{deg(value):9.4f} deg") for name, value in point.surfaces_rad.items()),
        ("normal load factor command", f"{point.commands['normal_load_factor']:9.4f} g"),
        ("mass", f"{point.mass_kg:9.1f} kg"),
    ]
    units = {"u_dot": "m/s2", "v_dot": "m/s2", "w_dot": "m/s2",
             "p_dot": "rad/s2", "q_dot": "rad/s2", "r_dot": "rad/s2"}
    print(f"Trim of {point.aircraft}: straight and level at {point.altitude_m:g} m, "
          f"{point.airspeed_mps:g} m/s true airspeed, engines running")
    for label, value in rows:
        print(f"  {label:<28s}{value}")
    print("  residual accelerations")
    for key, value in point.residuals.items():
        print(f"    {key:<26s}{value:10.2e} {units[key]}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``flightval`` argument parser with all subcommands."""
    parser = _Parser(
        prog="flightval",
        description=("Optimal command profiles for an aircraft whose actuators saturate, "
                     "validated on the nonlinear JSBSim model. Stages: trim -> linearize -> "
                     "optimize -> validate."),
        epilog="Run 'python -m flightval COMMAND --help' for a command's options.")
    parser.add_argument("--version", action="version", version=f"flightval {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = commands.add_parser("trim", help="trim straight and level flight and print the trim table",
                            description=("Trim the aircraft in straight and level flight with the engines "
                                         "running and the flight control system in the loop."))
    p.add_argument("--altitude-m", type=float, default=2500.0, help="altitude above sea level, m (default 2500)")
    p.add_argument("--airspeed-mps", type=float, default=67.0, help="true airspeed, m/s (default 67)")
    p.add_argument("--json", action="store_true", help="print the trim as one JSON object")
    _add_aircraft_options(p)
    p.set_defaults(handler=_cmd_trim)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return args.handler(args)
    except FlightvalError as error:
        print(f"flightval {args.command}: error: {error}", file=sys.stderr)
        return 1
