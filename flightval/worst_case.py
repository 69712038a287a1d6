"""The worst-case search: the conditions, within given ranges, that make a case's command fly worst.

A sweep file's ``[worst_case]`` table (:func:`worst_case_from_dict`) names a
quantity, ``"objective"`` (the scenario's objective at tf, worst in its
sense: for the reference, Ψ(tf) least turned to the left) or a criterion of
the scenario's ``[criteria]`` (its margin, least), and the ranges searched:
the steady wind and the payload of :mod:`flightval.perturbations` (those of
``[monte_carlo]`` when the sweep has one: the draws sample that box, the
search looks for its worst) and a 1-cosine gust (:class:`~flightval.perturbations.Gust`:
vertical and lateral amplitudes, length or duration at the trim airspeed,
start time). Every range whose lower bound is below its upper one is a
dimension; the others are fixed at their value.

The optimizer is SciPy's differential evolution with a fixed seed,
``updating="deferred"`` and no polishing, over each dimension's unit
coordinate (0 at the lower bound, 1 at the upper): each generation is one
call of its ``workers``, :class:`DaskMap`, which flies the whole population
as Dask tasks. Each evaluation is one flight of the case's command as a
Monte Carlo draw flies it (a fresh :class:`~flightval.aircraft.Simulation`,
:func:`~flightval.perturbations.perturb`, :func:`~flightval.validate.fly`),
with the gust as its disturbance; a flight that leaves the envelope is the
worst there is.

**At least as bad as the worst draw, by construction.** The draws are
flown once more first, each in its own conditions, and judged by the
quantity; the worst half of the population (at most) starts at the worst
draws' unit coordinates, which give their values to the last bit
(:meth:`~flightval.perturbations.MonteCarlo.unit_coordinates`), with no gust.
With turbulence, every flight of the search flies the worst draw's
turbulence (its seed): a random field is no parameter to choose, and so the
worst draw is a point of the search, flown again to the last bit. Differential
evolution keeps the best member it has seen, so what it ends on is no better
than that draw.
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightval.errors import FlightvalError
from flightval.perturbations import RANGES, Gust, MonteCarlo, Perturbation, from_unit, perturb, range_from
from flightval.runfolder import TimeHistory, make_folder, write_figures, write_json, write_time_history
from flightval.scenario import Scenario
from flightval.tasks import quiet_worker, unpack, worker_name
from flightval.trim import TrimPoint
from flightval.units import INCH_TO_M, LB_TO_KG, M_TO_FT, MPS_TO_FPS, MPS_TO_KT, RAD_TO_DEG, radians

#: ``quantity`` of the scenario's objective at tf (any other names a criterion of its ``[criteria]``).
OBJECTIVE = "objective"
#: The gust's amplitudes: up, and to the right of the trim's heading (m/s).
GUST_AMPLITUDES = ("gust_vertical_mps", "gust_lateral_mps")
#: How long the gust is: one of the two, its length flown at the trim airspeed or its duration.
GUST_EXTENTS = ("gust_length_m", "gust_duration_s")
GUST_RANGES = (*GUST_AMPLITUDES, *GUST_EXTENTS, "gust_start_s")
_SETTINGS = {"popsize": 5, "generations": 10}
WORST_CASE_KEYS = ("quantity", "seed", *_SETTINGS, *RANGES, *GUST_RANGES)
#: What each parameter reads as for a person, beside SI: (name, factor from SI). Winds in knots, the gust in ft/s
#: and its length in ft (as CS-25 states them), the payload in JSBSim's pounds and inches.
DISPLAY_UNITS = {
    "wind_north_mps": ("wind_north_kt", MPS_TO_KT), "wind_east_mps": ("wind_east_kt", MPS_TO_KT),
    "payload_mass_kg": ("payload_mass_lb", 1.0 / LB_TO_KG),
    **{f"payload_{axis}_m": (f"payload_{axis}_in", 1.0 / INCH_TO_M) for axis in "xyz"},
    "gust_vertical_mps": ("gust_vertical_fps", MPS_TO_FPS), "gust_lateral_mps": ("gust_lateral_fps", MPS_TO_FPS),
    "gust_length_m": ("gust_length_ft", M_TO_FT), "gust_duration_s": ("gust_duration_s", 1.0),
    "gust_start_s": ("gust_start_s", 1.0)}
WORST_CASE_FILE = "worst_case.json"


@dataclass(frozen=True)
class WorstCase:
    """A ``[worst_case]`` table, validated: the quantity, the optimizer's seed and sizes, the table's ranges (SI).

    The population is ``popsize`` times the dimensions (at least 5); a
    search flies it ``generations + 1`` times (the first population too).
    """

    quantity: str
    seed: int
    popsize: int
    generations: int
    ranges: dict[str, tuple[float, float]]

    def to_dict(self) -> dict:
        """The table as used."""
        return {"quantity": self.quantity, "seed": self.seed, "popsize": self.popsize,
                "generations": self.generations, **{name: list(bounds) for name, bounds in self.ranges.items()}}

    def bounds(self, monte_carlo: MonteCarlo | None) -> dict[str, tuple[float, float]]:
        """Every quantity's (lower, upper), SI: the wind and payload of ``monte_carlo`` (or of the table; not
        perturbed: (0, 0)), then the gust's."""
        steady = monte_carlo.ranges if monte_carlo is not None else self.ranges
        return {**{name: steady.get(name, (0.0, 0.0)) for name in RANGES},
                **{name: bounds for name, bounds in self.ranges.items() if name in GUST_RANGES}}


def worst_case_from_dict(data, monte_carlo: MonteCarlo | None, criteria: tuple[str, ...],
                         where: str) -> WorstCase:
    """Validate a ``[worst_case]`` table beside the sweep's ``[monte_carlo]`` (or None) and the names of its base
    scenario's ``criteria``; ``where`` names the file in messages.

    Raises
    ------
    FlightvalError
        An unknown key, a bad value, a wind or payload range beside ``[monte_carlo]`` (the search's box is its),
        a gust amplitude range without 0 as an end or its middle, a gust without its extent and start, or nothing
        to search.
    """
    if not isinstance(data, dict):
        raise FlightvalError(f"{where}: [worst_case] must be a table")
    for key in data:
        if key not in WORST_CASE_KEYS:
            raise FlightvalError(f"{where}: unknown key 'worst_case.{key}' (known: {', '.join(WORST_CASE_KEYS)})")
        if key in RANGES and monte_carlo is not None:
            raise FlightvalError(f"{where}: worst_case.{key}: the search's wind and payload ranges are "
                                 "[monte_carlo]'s, whose draws start it; give them there")
    quantity = data.get("quantity", OBJECTIVE)
    if quantity != OBJECTIVE and quantity not in criteria:
        raise FlightvalError(f"{where}: worst_case.quantity must be \"{OBJECTIVE}\" or a criterion of the scenario's "
                             f"[criteria] ({', '.join(criteria) or 'it has none'}), got {quantity!r}")
    settings = {key: data.get(key, default) for key, default in (("seed", None), *_SETTINGS.items())}
    for key, value in settings.items():
        minimum = 0 if key in ("seed", "generations") else 1
        if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
            raise FlightvalError(f"{where}: worst_case.{key} must be an integer of at least {minimum}, got {value!r}")
    ranges = {name: range_from(data[name], f"worst_case.{name}", where)
              for name in (*RANGES, *GUST_RANGES) if name in data}
    _check_gust(ranges, where)
    worst_case = WorstCase(quantity, ranges=ranges, **settings)
    if not SearchSpace(worst_case.bounds(monte_carlo)).dimensions:
        raise FlightvalError(f"{where}: [worst_case] has nothing to search: give a range with lower < upper "
                             f"({', '.join(GUST_RANGES)}, or the wind and payload of [monte_carlo])")
    return worst_case


def _check_gust(ranges: dict[str, tuple[float, float]], where: str) -> None:
    """Raise unless the gust's ranges make a gust, or none is given."""
    amplitudes = [name for name in GUST_AMPLITUDES if name in ranges]
    extents = [name for name in GUST_EXTENTS if name in ranges]
    if not amplitudes:
        given = [name for name in GUST_RANGES if name in ranges]
        if given:
            raise FlightvalError(f"{where}: worst_case.{given[0]} without a gust amplitude "
                                 f"({' or '.join(GUST_AMPLITUDES)})")
        return
    for name in amplitudes:
        lower, upper = ranges[name]
        # the draws fly no gust: the search starts from them at amplitude 0, which these three give exactly
        if not (lower == 0.0 or upper == 0.0 or lower == -upper):
            raise FlightvalError(f"{where}: worst_case.{name} must be [0, A], [-A, 0] or [-A, A], got "
                                 f"{list(ranges[name])}")
    if len(extents) != 1 or "gust_start_s" not in ranges:
        raise FlightvalError(f"{where}: a gust needs gust_start_s and one of {' or '.join(GUST_EXTENTS)}")
    if ranges[extents[0]][0] <= 0.0 or ranges["gust_start_s"][0] < 0.0:
        raise FlightvalError(f"{where}: worst_case.{extents[0]} must be above 0 and gust_start_s not below 0")


@dataclass(frozen=True)
class SearchSpace:
    """Every quantity's bounds (SI); those with lower < upper are the dimensions, searched in unit coordinates."""

    bounds: dict[str, tuple[float, float]]

    @property
    def dimensions(self) -> tuple[str, ...]:
        """The names searched, in :attr:`bounds`' order: each one coordinate of a point."""
        return tuple(name for name, (lower, upper) in self.bounds.items() if lower < upper)

    def values(self, point) -> dict[str, float]:
        """Every quantity at ``point`` (one unit coordinate per dimension), SI; a fixed one at its value."""
        units = dict(zip(self.dimensions, point, strict=True))
        return {name: from_unit(bounds, float(units.get(name, 0.0))) for name, bounds in self.bounds.items()}

    def draw_point(self, units: dict[str, float]) -> np.ndarray:
        """The point of a draw (its unit coordinate of each name of :data:`RANGES`): no gust, which the draws do
        not fly; its other coordinates in the middle."""
        def coordinate(name: str) -> float:
            if name in RANGES:
                return units[name]
            lower, upper = self.bounds[name]
            if name in GUST_AMPLITUDES:
                return 0.0 if lower == 0.0 else 1.0 if upper == 0.0 else 0.5
            return 0.5
        return np.array([coordinate(name) for name in self.dimensions])


def conditions(values: dict[str, float], trim: TrimPoint, turbulence: str,
               jsbsim_seed: int) -> tuple[Perturbation, Gust | None]:
    """The flight's perturbation and gust (None without gust ranges) at ``values`` (SI) from ``trim``."""
    perturbation = Perturbation.of(values, jsbsim_seed, turbulence)
    if not any(name in values for name in GUST_AMPLITUDES):
        return perturbation, None
    duration_s = values.get("gust_duration_s", values.get("gust_length_m", 0.0) / trim.airspeed_mps)
    return perturbation, Gust(vertical_mps=values.get("gust_vertical_mps", 0.0),
                              lateral_mps=values.get("gust_lateral_mps", 0.0), duration_s=duration_s,
                              start_s=values["gust_start_s"], heading_rad=trim.rigid_body.psi_rad)


def display_values(values: dict[str, float], trim: TrimPoint) -> dict[str, float]:
    """``values`` (SI) for a person (:data:`DISPLAY_UNITS`), with a gust's length and its duration at the trim
    airspeed both."""
    shown = dict(values)
    if "gust_duration_s" in values:
        shown["gust_length_m"] = values["gust_duration_s"] * trim.airspeed_mps
    elif "gust_length_m" in values:
        shown["gust_duration_s"] = values["gust_length_m"] / trim.airspeed_mps
    return {DISPLAY_UNITS[name][0]: value * DISPLAY_UNITS[name][1] for name, value in shown.items()}


# --- flights (run on the workers) ------------------------------------------------

def _fly(point, flight: dict):
    """Fly the case's command at ``point`` of the search: (replay, scenario, trim, values SI, mass properties)."""
    from flightval.aircraft import Simulation, load_spec
    from flightval.validate import NO_DISTURBANCE, fly

    scenario = Scenario.from_dict(flight["scenario"], source=flight["label"])
    trim = TrimPoint.from_dict(flight["trim"])
    values = SearchSpace({name: tuple(b) for name, b in flight["bounds"].items()}).values(point)
    perturbation, gust = conditions(values, trim, flight["turbulence"], flight["jsbsim_seed"])
    with tempfile.TemporaryDirectory(prefix="flightval-worst-") as tmp, quiet_worker():
        spec = load_spec(scenario.aircraft, unpack(flight["aircraft"], Path(tmp) / "aircraft"))
        sim = Simulation(spec)  # a fresh JSBSim per flight: it keeps turbulence states across flights
        start, mass = perturb(sim, trim, perturbation)
        replay = fly(sim, start, scenario, radians(np.asarray(flight["command_deg"], dtype=float)),
                     disturbance=gust or NO_DISTURBANCE)
    return replay, scenario, trim, values, mass


def rating(quantity: str, scenario: Scenario, trim: TrimPoint, replay) -> dict:
    """How bad a flight is: ``energy`` (what the search minimizes: -inf for a flight that left the envelope),
    ``value`` (the objective at tf in its unit, or the criterion's flown value in its unit; None when it left
    the envelope), ``margin`` and ``passed`` (a criterion's), ``unit``."""
    from flightval.criteria import evaluate

    if quantity == OBJECTIVE:
        objective = scenario.objective
        value = None if replay.diverged else objective.final_value(replay.signals)
        # the search minimizes: a minimized state is worst at its largest
        return {"value": value, "unit": objective.unit,
                "energy": -math.inf if value is None else -objective.sign * value}
    (criterion,) = [c for c in scenario.criteria if c.name == quantity]
    if replay.diverged:
        return {"value": None, "unit": criterion.unit, "margin": None, "passed": False, "energy": -math.inf}
    result = evaluate([criterion], replay.signals, trim)[quantity]
    return {"value": result.value, "unit": criterion.unit, "margin": result.margin, "passed": result.passed,
            "energy": result.margin}


def flight_rating(point, flight: dict) -> dict:
    """The :func:`rating` of one flight at ``point`` (unit coordinates) of ``flight`` (:func:`search`'s)."""
    replay, scenario, trim, _, _ = _fly(point, flight)
    return rating(flight["quantity"], scenario, trim, replay)


def flight_energy(point, flight: dict) -> float:
    """What differential evolution minimizes: the ``energy`` of :func:`flight_rating`."""
    return flight_rating(point, flight)["energy"]


def worst_flight_task(point, flight: dict) -> dict:
    """The flight at ``point`` with its files' contents: :func:`rating`, the values (SI), the time history
    (``signals`` as lists, ``units``), status, the heading change at tf (deg), mass and CG, the worker."""
    replay, scenario, trim, values, mass = _fly(point, flight)
    return {**rating(flight["quantity"], scenario, trim, replay), "values": values,
            "signals": {name: array.tolist() for name, array in replay.signals.items()}, "units": replay.units,
            "status": replay.status, "diverged": replay.diverged, "mass": mass,
            "psi_tf_nonlinear_deg": None if replay.diverged else float(replay.heading_change_rad[-1] * RAD_TO_DEG),
            "worker": worker_name()}


# --- the search (on the client) ---------------------------------------------------

def _gather(client, label: str, function, *iterables) -> list:
    """``function`` over ``iterables`` as Dask tasks on ``client``, one per item, results in their order;
    what is still running is cancelled when waiting stops (Ctrl-C, a failed task)."""
    items = [list(iterable) for iterable in iterables]
    keys = [f"{label}-{k}-{time.time_ns()}" for k in range(len(items[0]))]
    futures = client.map(function, *items, key=keys, pure=False)
    try:
        return client.gather(futures)
    except BaseException:
        client.cancel(futures)
        raise


class DaskMap:
    """Differential evolution's ``workers``: each call flies one population as Dask tasks on ``client``.

    Every point flown and its energy are kept, in the order flown (call 0
    is the initial population, call g generation g); ``log`` gets one line per call.
    """

    def __init__(self, client, label: str, log):
        self.client, self.label, self.log = client, label, log
        self.points: list[np.ndarray] = []
        self.energies: list[float] = []
        self.calls = 0

    def __call__(self, function, population) -> list[float]:
        """``function`` (differential evolution's objective) at each point of ``population``."""
        points = [np.array(point, dtype=float) for point in population]
        started = time.perf_counter()
        energies = [float(e) for e in _gather(self.client, f"worst-{self.label}-{self.calls}", function, points)]
        self.points += points
        self.energies += energies
        self.log(f"worst case {self.label}: {'generation ' + str(self.calls) if self.calls else 'initial population'}"
                 f", {len(points)} flights in {time.perf_counter() - started:.1f} s")
        self.calls += 1
        return energies

    def worst(self) -> tuple[np.ndarray, float]:
        """The first of the points flown whose energy is least, and that energy."""
        index = int(np.argmin(self.energies))
        return self.points[index], self.energies[index]


def _rate_draws(client, space: SearchSpace, monte_carlo: MonteCarlo, case_index: int, flight: dict,
                draws: list[dict], label: str) -> list[dict]:
    """Every draw that flew, flown again in its own conditions (its turbulence seed, no gust) and rated, worst
    first: ``draw``, ``point`` (its unit coordinates in ``space``), ``jsbsim_seed`` and its :func:`rating`."""
    flown = [draw for draw in draws if not draw.get("error")]
    if not flown:
        return []
    coordinates = [monte_carlo.unit_coordinates(case_index, draw["draw"]) for draw in flown]
    points = [space.draw_point(dict(zip(RANGES, units))) for _, units in coordinates]
    flights = [{**flight, "turbulence": monte_carlo.turbulence, "jsbsim_seed": seed} for seed, _ in coordinates]
    ratings = _gather(client, f"worst-{label}-draws", flight_rating, points, flights)
    rated = [{"draw": draw["draw"], "point": point, "jsbsim_seed": seed, **rated}
             for draw, point, (seed, _), rated in zip(flown, points, coordinates, ratings, strict=True)]
    return sorted(rated, key=lambda draw: draw["energy"])  # stable: of equally bad draws the first


def _initial_population(space: SearchSpace, worst_case: WorstCase, seeds: list[np.ndarray]) -> np.ndarray:
    """Differential evolution's first population, unit coordinates: a Latin hypercube of ``popsize`` times the
    dimensions (at least 5) points, its first rows (at most half) replaced by ``seeds``, worst first."""
    from scipy.stats import qmc

    dimensions = len(space.dimensions)
    size = max(5, worst_case.popsize * dimensions)
    population = qmc.LatinHypercube(d=dimensions, rng=np.random.default_rng(worst_case.seed)).random(size)
    seeded = seeds[: size // 2]
    population[: len(seeded)] = seeded
    return population


def search(client, worst_case: WorstCase, monte_carlo: MonteCarlo | None, case_index: int, formulation: str,
           flight: dict, draws: list[dict], log) -> tuple[dict, dict]:
    """The worst case of one case's command: differential evolution over ``worst_case``'s space on ``client``.

    Parameters
    ----------
    client : distributed.Client
        Where every flight runs, one task each.
    worst_case, monte_carlo : WorstCase, MonteCarlo or None
        The sweep's tables.
    case_index, formulation : int, str
        Which case and command (for the draws' seeds and for messages).
    flight : dict
        The case's ``scenario`` and ``trim`` (their dict layouts), ``command_deg`` (absolute, per sample),
        ``aircraft`` (:func:`flightval.tasks.pack` of its folder) and ``label``.
    draws : list of dict
        The case's Monte Carlo draws (``draw`` index, ``error`` when its task failed); empty without any.
    log : callable
        Takes one progress line per population flown.

    Returns
    -------
    (dict, dict)
        The result (:func:`_result`, JSON's types) and the worst flight (:func:`worst_flight_task`).
    """
    from scipy.optimize import differential_evolution

    started = time.perf_counter()
    space = SearchSpace(worst_case.bounds(monte_carlo))
    flight = {**flight, "bounds": {name: list(bounds) for name, bounds in space.bounds.items()},
              "quantity": worst_case.quantity, "turbulence": "none", "jsbsim_seed": 0}
    label = f"case {case_index}, {formulation}"
    rated = _rate_draws(client, space, monte_carlo, case_index, flight, draws, label) if monte_carlo else []
    if rated:
        flight.update(turbulence=monte_carlo.turbulence, jsbsim_seed=rated[0]["jsbsim_seed"])
    population = _initial_population(space, worst_case, [draw["point"] for draw in rated])
    mapper = DaskMap(client, label, log)
    optimum = differential_evolution(flight_energy, [(0.0, 1.0)] * len(space.dimensions), args=(flight,),
                                     maxiter=worst_case.generations, init=population, tol=0.0, atol=0.0,
                                     polish=False, updating="deferred", workers=mapper, rng=worst_case.seed)
    point, energy = mapper.worst()
    (flown,) = _gather(client, f"worst-{label}-flight", worst_flight_task, [point], [flight])
    result = _result(case_index, formulation, worst_case, flight, flown, rated, mapper, len(population))
    result.update(optimizer=optimum.message, wall_time_s=time.perf_counter() - started,
                  errors=_reproduction_errors(flown, energy, rated, mapper))
    return result, flown


#: A rating's keys a result and its worst draw report.
_RATING_KEYS = ("value", "unit", "margin", "passed")


def _result(case_index: int, formulation: str, worst_case: WorstCase, flight: dict, flown: dict, rated: list[dict],
            mapper: DaskMap, population: int) -> dict:
    """What a search found, as worst_case.json, summary.json and worst_case.csv hold it (SI and display units)."""
    trim = TrimPoint.from_dict(flight["trim"])
    worst_draw = rated[0] if rated else None
    return {"case": case_index, "formulation": formulation, "quantity": worst_case.quantity,
            **{key: flown.get(key) for key in _RATING_KEYS if key in flown},
            "status": flown["status"], "diverged": flown["diverged"],
            "psi_tf_nonlinear_deg": flown["psi_tf_nonlinear_deg"],
            "parameters": flown["values"], "display": display_values(flown["values"], trim),
            "turbulence": flight["turbulence"], "jsbsim_seed": flight["jsbsim_seed"], "mass": flown["mass"],
            "dimensions": list(SearchSpace(dict(flight["bounds"])).dimensions), "population": population,
            "generations": mapper.calls - 1, "seeded_draws": min(len(rated), population // 2),
            # the draws flown again to rank them, the search's flights, and the worst case's own flight for its files
            "flights": {"draws": len(rated), "search": len(mapper.points), "worst_case": 1,
                        "total": len(rated) + len(mapper.points) + 1},
            "worst_draw": None if worst_draw is None else {
                "draw": worst_draw["draw"], "jsbsim_seed": worst_draw["jsbsim_seed"],
                "status": "ok" if worst_draw["value"] is not None else "diverged",
                **{key: worst_draw[key] for key in _RATING_KEYS if key in worst_draw}}}


def _reproduction_errors(flown: dict, energy: float, rated: list[dict], mapper: DaskMap) -> list[str]:
    """What would break the search's promises: the worst case flown again to another value than the search's,
    or the worst draw flown in the first population to another than when it was ranked."""
    errors = []
    if flown["energy"] != energy:
        errors.append(f"the worst case flown again gave {flown['value']!r}, not the search's value: JSBSim's "
                      "flight did not repeat itself")
    if rated and mapper.energies[0] != rated[0]["energy"]:
        errors.append("the worst draw, flown again in the search's first population, did not repeat its value: "
                      "the search may end better than the draws")
    return errors


def describe(values: dict[str, float], trim: TrimPoint, separator: str = ", ") -> str:
    """The parameters of a flight (SI, knots for the winds), the wind, the payload and the gust joined by
    ``separator``: what a table row and a figure's title say."""
    shown = display_values(values, trim)
    parts = [f"wind N {values['wind_north_mps']:.2f} E {values['wind_east_mps']:.2f} m/s "
             f"({shown['wind_north_kt']:.1f}, {shown['wind_east_kt']:.1f} kt)",
             f"payload {values['payload_mass_kg']:.0f} kg at ({values['payload_x_m']:.2f}, "
             f"{values['payload_y_m']:.2f}, {values['payload_z_m']:.2f}) m"]
    if "gust_start_s" in values:
        up, right = (values.get(name, 0.0) for name in GUST_AMPLITUDES)
        length_m = values.get("gust_length_m", values.get("gust_duration_s", 0.0) * trim.airspeed_mps)
        parts.append(f"gust up {up:.2f} right {right:.2f} m/s over {length_m:.0f} m "
                     f"({length_m / trim.airspeed_mps:.2f} s) from {values['gust_start_s']:.2f} s")
    return separator.join(parts)


def worst_case_folder(formulation: str) -> str:
    """The folder of a formulation's worst case in its case's folder."""
    return f"worst_case-{formulation}"


def worst_case_history_file(formulation: str) -> str:
    """The worst flight's time history in :func:`worst_case_folder`."""
    return f"{formulation}_worst_case.csv"


def write_result(case_dir: Path, tables: dict, result: dict, flown: dict, nominal: TimeHistory | None) -> dict:
    """Write a worst case's folder in ``case_dir``: its flight's time history (full precision), its figure and,
    last, worst_case.json (``result`` with ``tables``, the sweep's tables it answers); returns ``result`` with
    its files (relative to ``case_dir``'s sweep folder)."""
    from flightval import plots

    folder = make_folder(case_dir / worst_case_folder(result["formulation"]))
    history = TimeHistory({name: np.asarray(v, dtype=float) for name, v in flown["signals"].items()}, flown["units"])
    csv_path = write_time_history(folder / worst_case_history_file(result["formulation"]), history)
    scenario = Scenario.from_dict(tables["scenario"], source=str(case_dir))
    trim = TrimPoint.from_dict(tables["trim"])
    title = f"worst case of {result['formulation']}, {_quantity_words(result, scenario)}\n" + describe(
        result["parameters"], trim, separator="\n")
    figures = write_figures(folder, "worst_case", plots.worst_case_figures(history, nominal, scenario, trim, title))
    base = case_dir.parent.parent
    result = {**result, "files": [str(path.relative_to(base)) for path in (csv_path, *figures)]}
    write_json(folder / WORST_CASE_FILE, {"tables": {k: tables[k] for k in ("worst_case", "monte_carlo")}, **result})
    return result


def read_result(case_dir: Path, formulation: str, tables: dict) -> dict | None:
    """A worst case written for the same ``worst_case`` and ``monte_carlo`` tables, or None."""
    try:
        data = json.loads((case_dir / worst_case_folder(formulation) / WORST_CASE_FILE).read_text())
    except (OSError, ValueError):
        return None
    if data.pop("tables", None) != {k: tables[k] for k in ("worst_case", "monte_carlo")}:
        return None
    return data


def _quantity_words(result: dict, scenario: Scenario) -> str:
    """The quantity and its worst value: ``psi(tf) -10.23 deg`` or ``phi_tf_abs_max margin -1.20 deg``."""
    if result["status"] != "ok":
        return f"left the envelope {result.get('diverged') or ''}".rstrip()
    if result["quantity"] == OBJECTIVE:
        return f"{scenario.objective.state}(tf) {result['value']:.2f} {scenario.objective.displayed_unit}"
    return f"{result['quantity']} {result['value']:.4g}, margin {result['margin']:.4g} {result['unit']}"


def result_row(result: dict) -> dict:
    """One row of worst_case.csv: the result flat, its parameters in SI and display units, its worst draw's."""
    scalars = {key: value for key, value in result.items() if not isinstance(value, (dict, list))}
    draw = result.get("worst_draw") or {}
    return {**{key: scalars.pop(key) for key in ("case", "formulation", "quantity", "status") if key in scalars},
            **scalars, **result.get("parameters", {}), **result.get("display", {}),
            **{f"flights_{key}": n for key, n in result.get("flights", {}).items()},
            "dimensions": " ".join(result.get("dimensions", [])),
            **{f"worst_draw_{key}": value for key, value in draw.items()},
            "errors": "; ".join(result.get("errors", [])), "files": " ".join(result.get("files", []))}


def result_lines(result: dict, scenario: Scenario, trim: TrimPoint) -> list[str]:
    """The printed table's lines of one worst case: what it is and what it took, its parameters, its files."""
    where = f"  Worst case, case {result['case']}, {result['formulation']}"
    if result["status"] == "failed":
        return [f"{where}: failed: {result['error']}"]
    draw = result["worst_draw"]
    compared = "no draws" if draw is None else (
        f"worst draw (draw {draw['draw']}) {_quantity_words({**result, **draw, 'diverged': None}, scenario)}")
    flights = result["flights"]
    return [f"{where}: {_quantity_words(result, scenario)}; {compared}; {flights['total']} flights "
            f"({flights['draws']} draws again, {result['population']} x {result['generations'] + 1} populations)",
            f"    {describe(result['parameters'], trim)}",
            f"    files: {result['files'][0].rsplit('/', 1)[0]}/"]
