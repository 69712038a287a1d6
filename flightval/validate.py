"""The validate stage: fly each formulation's optimal command in JSBSim and compare it with the linear prediction.

The replay flies the copy of the aircraft the optimize run stored
(``aircraft/<name>/`` of its folder), unless the caller names other files,
and starts at the run's trim. Each
sample's roll-angle command is held for the scenario's dt (zero-order hold),
the load-factor commands keep the scenario's fixed values (ny,c = 0, nz,c at
trim), the throttle keeps its trim value, and the scenario's limits are
imposed on all four actuators through their properties (a fault is just a
limit; the elevator's limits act here only). JSBSim flies its full nonlinear
6-DoF model with the longitudinal motion, which the lateral model the
optimizer used leaves out.

Every command is checked against the scenario's bounds before anything is
flown. A replay that leaves the :class:`Envelope` (or returns NaN, or touches
the ground) stops there: the time history up to that sample is still written,
and the formulation is reported as diverged. Nothing of the optimize run is
changed, nor any earlier validation: validate writes
``<formulation>_nonlinear.csv``, ``validation_*.png/pdf``, ``jsbsim/`` (see
:mod:`flightval.jsbsim_script`) and, last, ``validation.json`` into the run
folder the first time and into a new ``validation-<n>/`` after that
(:func:`flightval.runfolder.new_validation_dir`), all through
:mod:`flightval.runfolder`, which reads the run too.

Ctrl-C (:mod:`flightval.interrupt`) stops the replay being flown at the next
sample (its CSV holds the samples flown, like a diverged one's), flies no
further formulation, writes no figures, and writes validation.json marked
interrupted (:mod:`flightval.runfolder`, "Interrupted runs").
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from flightval import interrupt, runfolder
from flightval.aircraft import AircraftSpec, SavedState, Simulation, load_spec, position_state, rate_state
from flightval.criteria import flight_columns
from flightval.errors import FlightvalError
from flightval.objective import Objective
from flightval.pipeline import held_commands
from flightval.runfolder import RunFolder, TimeHistory
from flightval.scenario import Scenario
from flightval.trim import ACCEL_TOLERANCE_MPS2, ANGULAR_ACCEL_TOLERANCE_RAD_S2, TrimPoint, apply_trim
from flightval.units import RAD_TO_DEG, degrees, file_unit, radians

#: What a replay records at each sample besides the command and the surfaces, with SI units.
#: ``psi`` is the heading unwrapped over the replay (it may pass +-180 deg).
AIRFRAME_SIGNALS = {"psi": "rad", "phi": "rad", "theta": "rad", "beta": "rad", "alpha": "rad",
                    "p": "rad/s", "q": "rad/s", "r": "rad/s", "altitude": "m", "airspeed": "m/s",
                    "ny": "g", "nz": "g"}
#: Each surface's recorded signals: ``<surface>_<suffix>``.
SURFACE_SIGNALS = {"position": "rad", "rate": "rad/s", "cmd": "rad"}
#: The states whose values at tf validation.json and the tables show beside the heading: the roll-out's,
#: which the terminal conditions hold on the linear model and JSBSim need not.
FINAL_STATES = ("phi", "p", "r")


def final_state_key(state: str, kind: str) -> str:
    """The validation.json key of ``state`` at tf, ``kind`` "linear" or "nonlinear": ``p_tf_nonlinear_deg_s``."""
    return f"{state}_tf_{kind}_{file_unit(AIRFRAME_SIGNALS[state])[0]}"


@dataclass(frozen=True)
class Envelope:
    """Where a replay still means something (SI, rad); beyond it the replay stops.

    Far outside these bounds the aircraft is no longer doing the manoeuvre
    the linear model describes, and JSBSim's aerodynamic tables are
    extrapolated (or the state is already NaN). A contact point below the
    terrain (``gear_clearance`` of a sample, m; JSBSim reads 0 in contact) ends a replay too.
    """

    max_roll_rad: float = radians(90.0)
    airspeed_ratio: tuple[float, float] = (0.5, 1.5)
    alpha_rad: tuple[float, float] = (radians(-15.0), radians(25.0))
    max_altitude_change_m: float = 1000.0

    def violation(self, sample: dict[str, float], trim: TrimPoint) -> str | None:
        """What leaves the envelope at ``sample`` (a replay's signals at one sample), or None."""
        if not all(math.isfinite(value) for value in sample.values()):
            return "JSBSim returned a non-finite state (NaN)"
        if abs(sample["phi"]) > self.max_roll_rad:
            return f"roll angle {degrees(sample['phi']):.1f} deg is beyond +-{degrees(self.max_roll_rad):g} deg"
        lo, hi = (ratio * trim.airspeed_mps for ratio in self.airspeed_ratio)
        if not lo <= sample["airspeed"] <= hi:
            return (f"airspeed {sample['airspeed']:.1f} m/s is outside {lo:.1f} to {hi:.1f} m/s "
                    f"({self.airspeed_ratio[0]:g} to {self.airspeed_ratio[1]:g} times the trim's)")
        if not self.alpha_rad[0] <= sample["alpha"] <= self.alpha_rad[1]:
            return (f"angle of attack {degrees(sample['alpha']):.1f} deg is outside "
                    f"{degrees(self.alpha_rad[0]):g} to {degrees(self.alpha_rad[1]):g} deg")
        change = sample["altitude"] - trim.altitude_m
        if abs(change) > self.max_altitude_change_m:
            return f"altitude changed by {change:.0f} m, more than {self.max_altitude_change_m:g} m"
        if sample.get("gear_clearance", math.inf) <= 0.0:
            return (f"the landing gear touched the ground at {sample['altitude']:.1f} m "
                    "(JSBSim's ground reactions are no flight)")
        return None

    def to_dict(self) -> dict:
        """The bounds in degrees, for validation.json."""
        return {"max_roll_deg": degrees(self.max_roll_rad), "airspeed_ratio": list(self.airspeed_ratio),
                "alpha_deg": [degrees(a) for a in self.alpha_rad],
                "max_altitude_change_m": self.max_altitude_change_m, "stops_where_the_gear_touches_the_ground": True}


DEFAULT_ENVELOPE = Envelope()
#: The validation status of a solved formulation Ctrl-C kept from being flown.
NOT_FLOWN = "not flown"
#: A command may lie this many units in the last place (of the bound, in rad) outside the scenario's
#: bounds: what writing radians as degrees and reading them back changes (runfolder, "Precision").
COMMAND_BOUND_ULPS = 4


@dataclass(frozen=True)
class Replay:
    """One command profile flown in JSBSim, sampled at the command's samples (SI, rad).

    ``signals`` maps names (``time``, ``<control>_cmd``, the keys of
    :data:`AIRFRAME_SIGNALS` and ``<surface>_<position|rate|cmd>``) to
    arrays over the samples flown; ``units`` gives each one's SI unit.
    ``diverged`` says where and why the replay left the envelope, or is None;
    ``interrupted`` that Ctrl-C stopped it before the last sample.
    """

    signals: dict[str, np.ndarray]
    units: dict[str, str]
    start: TrimPoint
    diverged: str | None = None
    interrupted: bool = False
    #: JSBSim's full state at every sample flown, when :func:`fly` was asked to save it
    saved_states: tuple[SavedState, ...] = ()

    @property
    def status(self) -> str:
        """"ok", "diverged" or "interrupted"."""
        return "diverged" if self.diverged else "interrupted" if self.interrupted else "ok"

    @property
    def time_s(self) -> np.ndarray:
        return self.signals["time"]

    @property
    def heading_change_rad(self) -> np.ndarray:
        """Heading minus the trim's heading at each sample (the linear model's psi), rad."""
        return self.start.heading_change_rad(self.signals["psi"])

    @property
    def history(self) -> TimeHistory:
        """The replay as its CSV holds it."""
        return TimeHistory(self.signals, self.units)


@dataclass(frozen=True)
class FormulationValidation:
    """One formulation: its linear time history (absolute, SI), its replay in JSBSim and the files written."""

    name: str
    linear: TimeHistory
    replay: Replay
    files: dict[str, str] = field(default_factory=dict)

    @property
    def linear_heading_change_rad(self) -> np.ndarray:
        """The optimizer's heading minus the trim's at each sample, rad."""
        return self.replay.start.heading_change_rad(self.linear["psi"])

    @property
    def psi_tf_linear_deg(self) -> float:
        """Heading change at tf the optimizer predicted, deg."""
        return degrees(self.linear_heading_change_rad[-1])

    @property
    def psi_tf_nonlinear_deg(self) -> float | None:
        """Heading change at tf in JSBSim, deg; None when the replay diverged or was interrupted."""
        return None if self.replay.status != "ok" else degrees(self.replay.heading_change_rad[-1])

    def objective_linear(self, objective: Objective) -> float:
        """The objective's state at tf the optimizer predicted, as its CSV holds it, in the objective's unit."""
        return float(self.linear[objective.state][-1]) * objective.factor

    def objective_nonlinear(self, objective: Objective) -> float | None:
        """The objective's state at tf in JSBSim, in its unit; None when the replay diverged or was interrupted."""
        if self.replay.status != "ok":
            return None
        return objective.final_value(self.replay.signals)

    def final_states(self) -> dict:
        """:data:`FINAL_STATES` at tf as their CSVs hold them (deg, deg/s), predicted and flown (None when the
        replay diverged or was interrupted), by :func:`final_state_key`."""
        flown = self.replay.status == "ok"
        out = {}
        for state in FINAL_STATES:
            factor = file_unit(AIRFRAME_SIGNALS[state])[1]
            out[final_state_key(state, "linear")] = float(self.linear[state][-1]) * factor
            out[final_state_key(state, "nonlinear")] = float(self.replay.signals[state][-1]) * factor if flown else None
        return out

    def summary(self, scenario: Scenario) -> dict:
        """The comparison for validation.json and ``--json`` (degrees, m, m/s, g; the objective in its unit)."""
        simulated = (degrees(self.replay.start.heading_change_rad(self.linear["psi_simulated"][-1]))
                     if "psi_simulated" in self.linear else None)
        objective = scenario.objective
        out = {"psi_tf_linear_deg": self.psi_tf_linear_deg, "psi_tf_linear_simulated_deg": simulated,
               "psi_tf_nonlinear_deg": self.psi_tf_nonlinear_deg, **self.final_states(),
               **objective.summary_keys(), "objective_linear": self.objective_linear(objective),
               "objective_nonlinear": self.objective_nonlinear(objective),
               "status": self.replay.status, "diverged": self.replay.diverged,
               "flown_until_s": float(self.replay.time_s[-1]), "files": self.files}
        if scenario.criteria:  # as a sweep's columns: a flight that did not reach tf fails each, with no margin
            out["criteria"] = flight_columns(scenario.criteria, self.replay.signals if self.replay.status == "ok"
                                             else None, self.replay.start)
        if self.replay.status != "ok":
            return out
        s, start = self.replay.signals, self.replay.start
        out["psi_tf_difference_deg"] = self.psi_tf_nonlinear_deg - self.psi_tf_linear_deg

        def span(values, factor=1.0):
            return [float(values.min() * factor), float(values.max() * factor)]

        out.update({
            "altitude_change_tf_m": float(s["altitude"][-1] - start.altitude_m),
            "altitude_change_range_m": span(s["altitude"] - start.altitude_m),
            "airspeed_range_mps": span(s["airspeed"]), "nz_range_g": span(s["nz"]),
            "roll_angle_max_abs_deg": float(np.abs(s["phi"]).max() * RAD_TO_DEG),
            "sideslip_max_abs_deg": float(np.abs(s["beta"]).max() * RAD_TO_DEG),
            "surfaces": {name: {"position_range_deg": span(s[f"{name}_position"], RAD_TO_DEG),
                                "rate_range_deg_s": span(s[f"{name}_rate"], RAD_TO_DEG),
                                "position_limit_deg": [degrees(lim.position_min_rad),
                                                       degrees(lim.position_max_rad)],
                                "rate_limit_deg_s": [degrees(lim.rate_min_rad_s),
                                                     degrees(lim.rate_max_rad_s)]}
                         for name, lim in scenario.actuators.items()},
        })
        return out


@dataclass(frozen=True)
class Validation:
    """Every formulation of a run folder replayed; ``errors`` holds one line per diverged replay.

    ``folder`` holds its files (the run folder or its ``validation-<n>/``);
    ``aircraft`` is the folder of the aircraft flown, ``aircraft_differs``
    the files in which it differs from the run's (empty for the run's copy).
    ``not_flown`` lists the solved formulations Ctrl-C kept from being flown;
    ``interrupted`` says Ctrl-C stopped the validation.
    """

    run: RunFolder
    folder: Path
    aircraft: Path
    results: dict[str, FormulationValidation]
    errors: list[str]
    figures: list[Path]
    aircraft_differs: list[str] = field(default_factory=list)
    not_flown: list[str] = field(default_factory=list)

    @property
    def interrupted(self) -> bool:
        return bool(self.not_flown) or any(r.replay.interrupted for r in self.results.values())


def command_profile(history: TimeHistory, scenario: Scenario, source: Path) -> np.ndarray:
    """The absolute command of each sample (N values, rad) from an optimize time history.

    Raises
    ------
    FlightvalError
        No command column, a length that does not fit the scenario's horizon, or a non-finite value.
    """
    (control,) = scenario.controls
    key = f"{control}_cmd"
    if key not in history:
        raise FlightvalError(f"{source}: no column {runfolder.column_name(key, 'rad')}; the file is not an "
                             "optimize time history")
    samples = scenario.horizon.samples
    values = history[key]
    if len(values) != samples + 1:
        raise FlightvalError(f"{source}: {len(values)} rows, but the scenario's horizon has {samples} samples "
                             f"({samples + 1} rows, the last repeating the last command)")
    command = values[:-1]
    bad = np.flatnonzero(~np.isfinite(command))
    if bad.size:
        raise FlightvalError(f"{source}: the command of row {bad[0] + 1} is not a finite number")
    limits = scenario.controls[control]
    # the CSV holds degrees; read back to radians a value on a bound may differ from it by an ulp or two
    slack = COMMAND_BOUND_ULPS * np.spacing(max(abs(limits.min_rad), abs(limits.max_rad)))
    outside = np.flatnonzero((command < limits.min_rad - slack) | (command > limits.max_rad + slack))
    if outside.size:
        k = outside[0]
        raise FlightvalError(
            f"{source}: the command of row {k + 1}, {command[k] * RAD_TO_DEG:g} deg, is outside the scenario's "
            f"controls.{control}.limit_deg [{limits.min_rad * RAD_TO_DEG:g}, {limits.max_rad * RAD_TO_DEG:g}]; "
            "the file was changed after the run; rerun `python -m flightval optimize`")
    return command


# --- flying ------------------------------------------------------------------

def replay_start(trim: TrimPoint, scenario: Scenario, spec: AircraftSpec) -> TrimPoint:
    """The trim with the scenario's fixed commands: where every replay starts.

    Raises
    ------
    FlightvalError
        A surface's trim deflection outside the scenario's limits (the replay
        would start with a jump).
    """
    for name, lim in scenario.actuators.items():
        p0 = trim.surfaces_rad.get(name)
        if p0 is not None and not lim.position_min_rad <= p0 <= lim.position_max_rad:
            raise FlightvalError(f"scenario actuators.{name}: the trim deflection {degrees(p0):.2f} deg is "
                                 "outside its position limits; the replay starts from the trim")
    return replace(trim, commands={**trim.commands, **held_commands(scenario, spec, trim)})


def impose_limits(sim: Simulation, scenario: Scenario) -> None:
    """Impose the scenario's position and rate limits on every actuator of ``sim``."""
    scenario.check_aircraft(sim.spec)
    for name, lim in scenario.actuators.items():
        sim.set_surface_limits(name, position_min_rad=lim.position_min_rad, position_max_rad=lim.position_max_rad,
                               rate_min_rad_s=lim.rate_min_rad_s, rate_max_rad_s=lim.rate_max_rad_s)


def frames_per_sample(scenario: Scenario, sim: Simulation) -> int:
    """JSBSim frames in one sample of the scenario (an integer, or an error)."""
    ratio = scenario.dt_s / sim.dt_s
    frames = round(ratio)
    if frames < 1 or abs(ratio - frames) > 1e-9 * ratio:
        raise FlightvalError(f"the scenario's dt of {scenario.dt_s:g} s is not a whole number of JSBSim frames of "
                             f"{sim.dt_s:g} s; choose horizon.samples so that it is")
    return frames


def signal_units(sim: Simulation, scenario: Scenario) -> dict[str, str]:
    """Name -> SI unit of everything a replay records, in the order of its CSV."""
    (control,) = scenario.controls
    units = {"time": "s", f"{control}_cmd": "rad", **AIRFRAME_SIGNALS}
    for name in sim.spec.surfaces:
        units.update({f"{name}_{suffix}": unit for suffix, unit in SURFACE_SIGNALS.items()})
    return units


class Disturbance(Protocol):
    """What acts on a flight sample by sample besides its command, e.g. a gust
    (:class:`flightval.perturbations.Gust`), and what it records of itself."""

    #: name -> SI unit of the signals :meth:`sample` adds to every sample
    signals: dict[str, str]

    def apply(self, sim: Simulation, time_s: float) -> None:
        """Set ``sim`` for the sample held around ``time_s`` (s from the flight's start)."""

    def sample(self, sim: Simulation) -> dict[str, float]:
        """Its signals now, SI."""


class _NoDisturbance:
    """A flight with nothing but its command: it sets and records nothing."""

    signals: dict[str, str] = {}

    def apply(self, sim: Simulation, time_s: float) -> None:
        """Nothing to set."""

    def sample(self, sim: Simulation) -> dict[str, float]:
        """Nothing recorded."""
        return {}


#: :func:`fly`'s default: every flight without a disturbance sets no property more than before it had the hook.
NO_DISTURBANCE = _NoDisturbance()


def _sample(sim: Simulation, psi_before: float | None,
            disturbance: Disturbance = NO_DISTURBANCE) -> dict[str, float]:
    """The airframe and surface signals now, and the disturbance's; heading unwrapped from ``psi_before``."""
    body = sim.rigid_body()
    psi = body.psi_rad if psi_before is None else psi_before + math.remainder(body.psi_rad - psi_before,
                                                                               2.0 * math.pi)
    ny, nz = sim.load_factors_g()
    values = {"psi": psi, "phi": body.phi_rad, "theta": body.theta_rad, "beta": sim.beta_rad(),
              "alpha": sim.alpha_rad(), "p": body.p_rad_s, "q": body.q_rad_s, "r": body.r_rad_s,
              "altitude": body.altitude_m, "airspeed": sim.airspeed_mps(), "ny": ny, "nz": nz}
    clearance = sim.gear_clearance_m()
    if clearance is not None:  # not recorded: only the envelope looks at it
        values["gear_clearance"] = clearance
    fcs = sim.fcs_states()
    for name, surface in sim.spec.surfaces.items():
        values[f"{name}_position"] = fcs[position_state(name)]
        values[f"{name}_rate"] = fcs[rate_state(name)]
        values[f"{name}_cmd"] = sim.get(surface.prop("cmd-rad"))
    values.update(disturbance.sample(sim))
    return values


def fly(sim: Simulation, trim: TrimPoint, scenario: Scenario, command_rad: np.ndarray,
        envelope: Envelope = DEFAULT_ENVELOPE, save_states: bool = False,
        disturbance: Disturbance = NO_DISTURBANCE) -> Replay:
    """Fly a command profile open loop in JSBSim from the trim, zero-order hold at the scenario's dt.

    Parameters
    ----------
    sim : Simulation
        A loaded JSBSim instance of the scenario's aircraft (reset here).
    trim : TrimPoint
        The optimize run's trim; see :func:`replay_start` for the commands.
    scenario : Scenario
        Horizon, fixed commands and every actuator's limits.
    command_rad : ndarray
        The absolute command of each sample, rad (N values).
    envelope : Envelope
        Where the replay stops.
    save_states : bool
        Also keep JSBSim's full state at every sample (``Replay.saved_states``),
        what :func:`flightval.linearize.linearize_along` restores.
    disturbance : Disturbance
        Applied before each sample is flown, at the sample's middle (a
        zero-order hold is closest to a continuous disturbance there); its
        signals are recorded with the others. By default none (:data:`NO_DISTURBANCE`).

    Returns
    -------
    Replay
        Every signal at samples 0..N, or up to the sample that left the
        envelope (then ``diverged`` says why), or up to the last sample
        flown before Ctrl-C (then ``interrupted`` is True).
    """
    flight = Flight.from_trim(sim, trim, scenario, envelope, int(save_states), disturbance)
    flight.fly(command_rad)
    return flight.replay(np.asarray(command_rad, dtype=float))


@dataclass
class Flight:
    """A flight in JSBSim under way: the samples flown so far, flown on by :meth:`fly` a piece at a time.

    :func:`fly` flies a whole command at once; :mod:`flightval.replan` flies
    one interval, plans, and flies on, and flies each plan's continuation
    from a saved state (:meth:`resumed`). ``rows`` holds the signals of
    samples ``first_sample``, ``first_sample + 1``, ...; ``commands`` the
    command held over each sample flown (rad); ``saved`` JSBSim's state at
    every ``save_every``-th row from the first (0: none). ``start`` is where the flight began (the
    reference of the heading change and of the envelope).
    """

    sim: Simulation
    start: TrimPoint
    scenario: Scenario
    envelope: Envelope
    save_every: int
    disturbance: Disturbance
    first_sample: int = 0
    rows: list = field(default_factory=list)
    commands: list = field(default_factory=list)
    saved: list = field(default_factory=list)
    diverged: str | None = None

    @classmethod
    def from_trim(cls, sim: Simulation, trim: TrimPoint, scenario: Scenario, envelope: Envelope = DEFAULT_ENVELOPE,
                  save_every: int = 0, disturbance: Disturbance = NO_DISTURBANCE) -> Flight:
        """A flight of ``sim`` put at the trim with the scenario's fixed commands and limits, no sample flown."""
        start = replay_start(trim, scenario, sim.spec)
        impose_limits(sim, scenario)
        apply_trim(sim, start)
        flight = cls(sim, start, scenario, envelope, save_every, disturbance)
        flight._record(None)
        return flight

    @classmethod
    def resumed(cls, sim: Simulation, state: SavedState, sample: int, psi_rad: float, start: TrimPoint,
                scenario: Scenario, envelope: Envelope = DEFAULT_ENVELOPE, save_every: int = 0) -> Flight:
        """A flight of ``sim`` from ``state``, JSBSim's state at sample ``sample`` of a flight that began at
        ``start``, its heading unwrapped from ``psi_rad`` (that flight's psi there); no disturbance. Restoring a
        state puts JSBSim's wind back to its initial condition's."""
        impose_limits(sim, scenario)
        sim.restore_state(state)
        flight = cls(sim, start, scenario, envelope, save_every, NO_DISTURBANCE, first_sample=sample)
        flight._record(psi_rad)
        return flight

    @property
    def sample(self) -> int:
        """The sample the flight is at now."""
        return self.first_sample + len(self.rows) - 1

    @property
    def stopped(self) -> bool:
        """Whether it left the envelope (it flies no further)."""
        return self.diverged is not None

    def _record(self, psi_before: float | None) -> None:
        self.rows.append(_sample(self.sim, psi_before, self.disturbance))
        if self.save_every and (len(self.rows) - 1) % self.save_every == 0:
            self.saved.append(self.sim.save_state())

    def fly(self, command_rad) -> bool:
        """Fly the samples of ``command_rad`` (absolute, rad, one per sample) from here; False if the flight left
        the envelope or Ctrl-C came before the last of them was flown."""
        frames = frames_per_sample(self.scenario, self.sim)
        (control,) = self.scenario.controls
        for command in command_rad:
            if self.stopped or interrupt.requested():
                return False
            k = self.sample
            self.sim.set_command(control, float(command))
            self.disturbance.apply(self.sim, (k + 0.5) * self.scenario.dt_s)
            self.sim.step(frames)
            self.commands.append(float(command))
            self._record(self.rows[-1]["psi"])
            why = self.envelope.violation(self.rows[-1], self.start)
            if why is not None:
                self.diverged = f"at t = {(k + 1) * self.scenario.dt_s:.2f} s: {why}"
        return not self.stopped

    def replay(self, command_rad: np.ndarray | None = None) -> Replay:
        """What was flown as a :class:`Replay`, its command column ``command_rad`` (default: the commands flown),
        interrupted where it did not diverge and flew fewer samples than that command (default: than the
        scenario's samples from the first)."""
        (control,) = self.scenario.controls
        units = {**signal_units(self.sim, self.scenario), **self.disturbance.signals}
        rows = self.rows
        samples = self.scenario.horizon.samples - self.first_sample if command_rad is None else len(command_rad)
        command = np.asarray(self.commands or [math.nan], dtype=float) if command_rad is None else command_rad
        # row k holds the command flown from sample k on; the last row repeats it
        signals = {"time": (self.first_sample + np.arange(len(rows))) * self.scenario.dt_s,
                   f"{control}_cmd": command[np.minimum(np.arange(len(rows)), len(command) - 1)]}
        signals.update({name: np.array([row[name] for row in rows]) for name in units if name not in signals})
        return Replay(signals, units, self.start, self.diverged,
                      interrupted=len(rows) <= samples and not self.diverged, saved_states=tuple(self.saved))


# --- the stage ---------------------------------------------------------------

def _replay_formulation(run: RunFolder, folder: Path, name: str, linear: TimeHistory, command: np.ndarray,
                        sim: Simulation, properties: list,
                        envelope: Envelope) -> tuple[FormulationValidation, str | None]:
    """Fly a formulation's command, write its nonlinear CSV and JSBSim script to ``folder``; (result, error or None)."""
    from flightval import jsbsim_script

    replay = fly(sim, run.trim, run.scenario, command, envelope)
    csv_path = runfolder.write_nonlinear(folder, name, replay.history)
    result = FormulationValidation(name, linear, replay)
    script, profile = jsbsim_script.write_replay_script(runfolder.jsbsim_root(folder), name, sim, run.scenario,
                                                        properties, command, result.psi_tf_nonlinear_deg)
    result = replace(result, files={"nonlinear_csv": str(csv_path.relative_to(run.path)),
                                    "jsbsim_script": str(script.relative_to(run.path)),
                                    "jsbsim_profile_csv": str(profile.relative_to(run.path))})
    if not replay.diverged:
        return result, None
    return result, (f"{name}: the JSBSim replay left the envelope {replay.diverged}; it stopped there and its "
                    f"time history up to then is in {csv_path}; the command in {runfolder.history_file(name)} is "
                    "not flyable by the nonlinear aircraft")


def _fly_all(run: RunFolder, folder: Path, sim: Simulation, start: TrimPoint, envelope: Envelope,
             histories: dict[str, TimeHistory], commands: dict[str, np.ndarray],
             progress: bool) -> tuple[dict[str, FormulationValidation], list[str], list[Path], list[str]]:
    """Fly each formulation's command (rad, by name) into ``folder``: (results, error lines, figures, not flown).

    After Ctrl-C no further formulation is flown (they are returned as not
    flown), and if that stopped a replay or kept one from being flown, no figure is drawn.
    """
    from flightval import jsbsim_script, plots

    results, errors, not_flown = {}, [], []
    with runfolder.writing_into(folder):
        jsbsim_script.write_jsbsim_root(runfolder.jsbsim_root(folder), sim, start)
        properties = jsbsim_script.start_properties(sim.spec, start, run.scenario, sim.engine_properties())
        for name in run.solved:
            if interrupt.requested():
                not_flown.append(name)
                continue
            began = time.perf_counter()
            results[name], error = _replay_formulation(run, folder, name, histories[name], commands[name], sim,
                                                       properties, envelope)
            errors += [error] if error else []
            if progress and not interrupt.requested():
                objective = run.scenario.objective
                outcome = (f"left the envelope {results[name].replay.diverged}" if error else
                           f"{objective.state}(tf) {results[name].objective_nonlinear(objective):.3f} "
                           f"{objective.displayed_unit}")
                _note(f"validate {name}: flown in JSBSim in {time.perf_counter() - began:.1f} s, {outcome}")
        flown = {name: r for name, r in results.items() if r.replay.status == "ok"}
        stopped = bool(not_flown) or any(r.replay.interrupted for r in results.values())
        figures = runfolder.write_figures(folder, "validate", plots.validation_figures(
            {n: r.linear for n, r in flown.items()}, {n: r.replay.history for n, r in flown.items()},
            run.scenario, run.trim)) if flown and not stopped else []
    return results, errors, figures, not_flown


def replay_aircraft(run: RunFolder, aircraft: str | None = None,
                    aircraft_dir: str | Path | None = None) -> tuple[AircraftSpec, list[str]]:
    """The aircraft a replay flies, and the files in which it differs from the one the run used.

    Parameters
    ----------
    run : RunFolder
        The optimize run (its ``aircraft/<name>/`` copy and the SHA-256 of
        each file summary.json recorded).
    aircraft, aircraft_dir : optional
        Other files to fly: aircraft ``aircraft`` (the run's by default) in
        ``aircraft_dir`` (see :func:`flightval.aircraft.aircraft_dir`). With
        neither, the run's own copy.

    Returns
    -------
    (AircraftSpec, list of str)
        The aircraft, and the files (relative paths) where it differs from
        the run's; empty for the run's copy.

    Raises
    ------
    FlightvalError
        The run has no aircraft copy (an earlier flightval wrote it) and no
        other files are given, or its copy was changed after the run.
    """
    record = run.summary.get("aircraft")
    if aircraft is None and aircraft_dir is None:
        if not isinstance(record, dict):
            raise FlightvalError(f"{run.path}: no copy of the aircraft flown ({runfolder.AIRCRAFT_COPY}/<name>/; an "
                                 "earlier flightval wrote the run); rerun `python -m flightval optimize`, or fly "
                                 "other files with --aircraft-dir")
        copy = runfolder.aircraft_copy(run.path, record["name"])
        changed = runfolder.differing_files(record["sha256"], copy, missing="missing", added="added")
        if changed:
            raise FlightvalError(f"{copy}: the run's copy of its aircraft was changed after the run "
                                 f"({', '.join(changed)}); to fly other files, give them with --aircraft-dir")
        return load_spec(record["name"], copy.parent), []
    spec = load_spec(aircraft if aircraft is not None else run.scenario.aircraft, aircraft_dir)
    if not isinstance(record, dict):
        return spec, ["all (the run holds no copy of its aircraft to compare with)"]
    return spec, runfolder.differing_files(record["sha256"], spec.directory)


def _trim_residual(sim: Simulation) -> str | None:
    """How far the state set is from a trim (the largest rigid-body acceleration), or None within tolerance."""
    d = sim.rigid_body_derivatives()
    linear = max(abs(d[k]) for k in ("u_dot", "v_dot", "w_dot"))
    angular = max(abs(d[k]) for k in ("p_dot", "q_dot", "r_dot"))
    if linear < ACCEL_TOLERANCE_MPS2 and angular < ANGULAR_ACCEL_TOLERANCE_RAD_S2:
        return None
    return f"accelerations up to {linear:.2g} m/s2 and {angular:.2g} rad/s2 there"


def validate_run(run_dir: str | Path, aircraft: str | None = None, aircraft_dir: str | Path | None = None,
                 envelope: Envelope = DEFAULT_ENVELOPE, progress: bool = False) -> Validation:
    """Replay every solved formulation of an optimize run in JSBSim and write the comparison beside it.

    Parameters
    ----------
    run_dir : path
        A complete folder written by ``optimize`` (see
        :func:`flightval.runfolder.newest_run_folder`).
    aircraft, aircraft_dir : optional
        Fly other files than the run's own copy of its aircraft (see
        :func:`replay_aircraft`); one line on stderr says where they differ.
    envelope : Envelope
        Where a replay stops as diverged.
    progress : bool
        One line on stderr per formulation flown.

    Returns
    -------
    Validation
        Per formulation the linear and nonlinear results; one line in
        ``errors`` for each replay that diverged (its files are written too).
        Its files are in ``folder``: the run folder for the first validation,
        a new ``validation-<n>/`` for each later one (an earlier validation
        is never written over; see :func:`flightval.runfolder.new_validation_dir`).

    Raises
    ------
    FlightvalError
        The folder is not a complete optimize run (:func:`flightval.runfolder.read_run`),
        has no solved formulation, its aircraft copy is missing or changed, the aircraft
        or a time history does not fit its scenario, or a command is outside its bounds.
    flightval.interrupt.Interrupted
        Ctrl-C before anything was flown (nothing was written). Ctrl-C later
        stops the replays (see the module docstring; ``Validation.interrupted``).
    """
    run = runfolder.read_run(run_dir)
    if not run.solved:
        raise FlightvalError(f"{run.path}: no solved formulation to replay ({runfolder.SUMMARY_FILE}: none of "
                             f"{', '.join(run.summary['formulations']) or 'its formulations'} has a solution)")
    histories = {name: run.time_history(name) for name in run.solved}
    # every command checked before anything is loaded, flown or written
    commands = {name: command_profile(history, run.scenario, run.path / runfolder.history_file(name))
                for name, history in histories.items()}
    spec, differs = replay_aircraft(run, aircraft, aircraft_dir)
    sim = Simulation(spec)
    start = replay_start(run.trim, run.scenario, spec)
    impose_limits(sim, run.scenario)
    apply_trim(sim, start)
    _note_what_is_flown(run, sim, differs)
    interrupt.check("before anything was flown; nothing was written")
    folder = runfolder.new_validation_dir(run.path)
    results, errors, figures, not_flown = _fly_all(run, folder, sim, start, envelope, histories, commands,
                                                   progress)
    validation = Validation(run, folder, spec.directory, results, errors, figures, differs, not_flown)
    _write_validation_json(validation, sim, envelope)
    return validation


def _note_what_is_flown(run: RunFolder, sim: Simulation, differs: list[str]) -> None:
    """A line on stderr where the aircraft flown differs from the run's copy (is its trim still one?), and
    one where the run was interrupted (what it solved is flown)."""
    if differs:
        residual = _trim_residual(sim)
        _note(f"validate: flying {sim.spec.directory}, which differs from the run's copy of its aircraft in "
              f"{', '.join(differs)}; the run's trim is "
              + (f"no longer a trim of these files ({residual})" if residual else "still a trim of these files"))
    if run.interrupted:
        _note(f"validate: {run.path} was interrupted ({interrupt.describe(run.summary.get('interrupted_by'))} during "
              f"{run.summary.get('interrupted_during')}); "
              f"flying what it solved: " + ", ".join(
                  f"{name} ({run.summary['formulations'][name]['status']})" for name in run.solved))


def _write_validation_json(validation: Validation, sim: Simulation, envelope: Envelope) -> None:
    """validation.json of ``validation`` (flown by ``sim`` within ``envelope``), written last into its folder."""
    run, folder, spec = validation.run, validation.folder, sim.spec
    formulations = {name: r.summary(run.scenario) for name, r in validation.results.items()}
    formulations.update({name: {"status": NOT_FLOWN} for name in validation.not_flown})
    runfolder.write_validation(folder, {
        "run_dir": str(run.path), "validation_dir": str(folder), "versions": runfolder.versions(),
        "aircraft": {"name": spec.name, "flown": str(spec.directory), "differs_from_run": validation.aircraft_differs},
        "jsbsim_dt_s": sim.dt_s, "frames_per_sample": frames_per_sample(run.scenario, sim),
        "envelope": envelope.to_dict(),
        **({"criteria": [c.to_dict() for c in run.scenario.criteria]} if run.scenario.criteria else {}),
        "formulations": formulations,
        "figures": [p.name for p in validation.figures], "errors": validation.errors,
        "notes": {"psi": "psi_tf_*_deg: heading change from the trim at tf; JSBSim heading is clockwise "
                         "positive, so a turn to the left is negative",
                  **({"criteria": "formulations.<name>.criteria: each criterion's value and margin in its unit "
                                  "(positive inside its limit) and whether it passed; the envelope's own checks "
                                  "are apart (status, diverged)"} if run.scenario.criteria else {})}},
        interrupted=validation.interrupted)


def _note(message: str) -> None:
    print(message, file=sys.stderr, flush=True)
