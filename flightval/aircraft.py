"""JSBSim access: find an aircraft, load it, and read or set its state in SI units.

This is the only module that talks to JSBSim. Everything it returns is in SI
units and radians; JSBSim's imperial units are converted here.

An aircraft is a folder ``<aircraft_dir>/<name>/`` with the JSBSim model
``<name>.xml`` and a manifest ``flightval.toml`` that names the properties of
the flight control system: its commands, its integrator states and its
surfaces (see ``aircraft/twin_turboprop/flightval.toml``).
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

import jsbsim
import numpy as np

from flightval.console import c_stdout_to
from flightval.errors import FlightvalError

FT_TO_M = 0.3048
M_TO_FT = 1.0 / FT_TO_M
SLUG_TO_KG = 14.593902937
LB_TO_KG = 0.45359237

#: Where the shipped aircraft live; ``FLIGHTVAL_AIRCRAFT_DIR`` or an explicit
#: ``aircraft_dir`` argument points flightval at a user's own folder instead.
SHIPPED_AIRCRAFT_DIR = Path(__file__).resolve().parent.parent / "aircraft"

#: Rigid-body derivative properties JSBSim computes, with the SI factor that
#: converts each to m/s^2, rad/s^2, rad/s or m/s.
RIGID_BODY_DERIVATIVES = {
    "u_dot": ("accelerations/udot-ft_sec2", FT_TO_M),
    "v_dot": ("accelerations/vdot-ft_sec2", FT_TO_M),
    "w_dot": ("accelerations/wdot-ft_sec2", FT_TO_M),
    "p_dot": ("accelerations/pdot-rad_sec2", 1.0),
    "q_dot": ("accelerations/qdot-rad_sec2", 1.0),
    "r_dot": ("accelerations/rdot-rad_sec2", 1.0),
    "phi_dot": ("velocities/phidot-rad_sec", 1.0),
    "theta_dot": ("velocities/thetadot-rad_sec", 1.0),
    "psi_dot": ("velocities/psidot-rad_sec", 1.0),
    "h_dot": ("velocities/h-dot-fps", FT_TO_M),
}


@dataclass(frozen=True)
class Command:
    """An input of the FCS: a pilot or guidance command."""

    name: str
    property: str
    unit: str


@dataclass(frozen=True)
class FcsState:
    """A dynamic state of the FCS, held in a property, with its derivative's property."""

    name: str
    property: str
    derivative: str
    unit: str


@dataclass(frozen=True)
class Surface:
    """A control-surface actuator: second order, with position and rate limits.

    All its properties live under ``prefix`` (e.g. ``fcs/aileron-left``).
    """

    name: str
    prefix: str

    def prop(self, suffix: str) -> str:
        """The full property name of ``suffix`` (e.g. ``position-rad``)."""
        return f"{self.prefix}/{suffix}"

    def limit_properties(self, position_min_rad: float, position_max_rad: float,
                         rate_min_rad_s: float, rate_max_rad_s: float) -> dict[str, float]:
        """The properties, with their values, that impose these position (rad) and rate (rad/s) limits."""
        return {self.prop("position-min-rad"): position_min_rad, self.prop("position-max-rad"): position_max_rad,
                self.prop("rate-min-rad_s"): rate_min_rad_s, self.prop("rate-max-rad_s"): rate_max_rad_s}

    @property
    def states(self) -> tuple[FcsState, FcsState]:
        """Position (rad) and rate (rad/s) as FCS states."""
        return (
            FcsState(f"{self.name}_position", self.prop("position-rad"),
                     self.prop("position-dot-rad_s"), "rad"),
            FcsState(f"{self.name}_rate", self.prop("rate-rad_s"),
                     self.prop("rate-dot-rad_s2"), "rad/s"),
        )


@dataclass(frozen=True)
class AircraftSpec:
    """What flightval knows about an aircraft: where its model is and how its FCS is wired."""

    name: str
    directory: Path
    jsbsim_dt_s: float
    commands: dict[str, Command]
    integrators: tuple[FcsState, ...]
    surfaces: dict[str, Surface]
    trim_elevator_surface: str
    trim_elevator_integrator: str
    throttles: tuple[str, ...]

    @property
    def fcs_states(self) -> tuple[FcsState, ...]:
        """Every FCS state: the integrators, then position and rate of each surface."""
        surface_states = tuple(s for surface in self.surfaces.values() for s in surface.states)
        return self.integrators + surface_states


def tank_properties(contents_kg: tuple[float, ...]) -> dict[str, float]:
    """The JSBSim properties, with their values in lbs, that hold ``contents_kg`` in each tank."""
    return {f"propulsion/tank[{i}]/contents-lbs": kg / LB_TO_KG for i, kg in enumerate(contents_kg)}


def jsbsim_engine_dir() -> Path:
    """JSBSim's own engine library (the jsbsim wheel's ``engine/``): where aircraft find engines by reference."""
    return Path(jsbsim.get_default_root_dir()) / "engine"


def aircraft_dir(explicit: str | os.PathLike | None = None) -> Path:
    """The folder that holds aircraft: ``explicit``, else $FLIGHTVAL_AIRCRAFT_DIR, else the shipped one."""
    if explicit is not None:
        return Path(explicit)
    return Path(os.environ.get("FLIGHTVAL_AIRCRAFT_DIR", SHIPPED_AIRCRAFT_DIR))


def available_aircraft(directory: Path) -> list[str]:
    """Names of the aircraft in ``directory`` (folders with a model and a manifest)."""
    if not directory.is_dir():
        return []
    return sorted(p.name for p in directory.iterdir()
                  if (p / f"{p.name}.xml").is_file() and (p / "flightval.toml").is_file())


def load_spec(name: str, directory: str | os.PathLike | None = None) -> AircraftSpec:
    """Read the manifest of aircraft ``name``.

    Parameters
    ----------
    name : str
        Folder name of the aircraft, e.g. ``"twin_turboprop"``.
    directory : path, optional
        Folder that holds aircraft; see :func:`aircraft_dir`.

    Raises
    ------
    FlightvalError
        Unknown aircraft, or a manifest with a missing or malformed entry.
    """
    root = aircraft_dir(directory)
    folder = root / name
    manifest = folder / "flightval.toml"
    if not (folder / f"{name}.xml").is_file() or not manifest.is_file():
        known = ", ".join(available_aircraft(root)) or "none"
        raise FlightvalError(
            f"unknown aircraft '{name}' in {root} (available: {known}); "
            "an aircraft is a folder NAME/ with NAME.xml and flightval.toml")
    try:
        with manifest.open("rb") as f:
            data = tomllib.load(f)
        commands = {key: Command(key, value["property"], value["unit"])
                    for key, value in data["commands"].items()}
        integrators = tuple(FcsState(i["name"], i["property"], i["derivative"], i["unit"])
                            for i in data["integrators"])
        surfaces = {key: Surface(key, prefix) for key, prefix in data["surfaces"].items()}
        trim = data["trim"]
        spec = AircraftSpec(
            name=name, directory=folder, jsbsim_dt_s=float(data["jsbsim_dt_s"]),
            commands=commands, integrators=integrators, surfaces=surfaces,
            trim_elevator_surface=trim["elevator_surface"],
            trim_elevator_integrator=trim["elevator_integrator"],
            throttles=tuple(trim["throttles"]))
    except (KeyError, TypeError, ValueError, tomllib.TOMLDecodeError) as error:
        raise FlightvalError(f"{manifest}: malformed manifest ({error!r})") from None
    for key in ("roll_angle", "lateral_load_factor", "normal_load_factor"):
        if key not in spec.commands:
            raise FlightvalError(f"{manifest}: [commands] needs '{key}'")
    if spec.trim_elevator_surface not in spec.surfaces:
        raise FlightvalError(f"{manifest}: trim.elevator_surface "
                             f"'{spec.trim_elevator_surface}' is not a surface")
    if spec.trim_elevator_integrator not in {i.name for i in spec.integrators}:
        raise FlightvalError(f"{manifest}: trim.elevator_integrator "
                             f"'{spec.trim_elevator_integrator}' is not an integrator")
    return spec


@dataclass(frozen=True)
class RigidBodyState:
    """The airframe's state: altitude, body velocities and rates, Euler angles (SI, rad)."""

    altitude_m: float
    u_mps: float
    v_mps: float
    w_mps: float
    p_rad_s: float = 0.0
    q_rad_s: float = 0.0
    r_rad_s: float = 0.0
    phi_rad: float = 0.0
    theta_rad: float = 0.0
    psi_rad: float = 0.0


class Simulation:
    """One loaded JSBSim instance of an aircraft, with SI accessors.

    Parameters
    ----------
    spec : AircraftSpec
        The aircraft, from :func:`load_spec`.
    dt_s : float, optional
        JSBSim frame time in s; the manifest's ``jsbsim_dt_s`` by default.
        It must be set before the model is loaded, since JSBSim freezes
        component time steps at load.
    """

    def __init__(self, spec: AircraftSpec, dt_s: float | None = None):
        self.spec = spec
        self.dt_s = float(dt_s if dt_s is not None else spec.jsbsim_dt_s)
        if not (self.dt_s > 0.0 and math.isfinite(self.dt_s)):
            raise FlightvalError(f"JSBSim time step must be positive, got {self.dt_s} s")
        jsbsim.FGJSBBase().debug_lvl = 0
        with c_stdout_to("devnull"):
            fdm = jsbsim.FGFDMExec(None)
            fdm.set_debug_level(0)
            fdm.set_aircraft_path(str(spec.directory.parent))
            fdm.set_engine_path(str(jsbsim_engine_dir()))
            fdm.set_systems_path(str(spec.directory / "Systems"))
            fdm.set_dt(self.dt_s)
            loaded = fdm.load_model(spec.name)
        if not loaded:
            raise FlightvalError(f"JSBSim could not load aircraft '{spec.name}' from {spec.directory}")
        self.fdm = fdm
        missing = [s.property for s in spec.fcs_states if not fdm.query_property_catalog(s.property)]
        missing += [s.derivative for s in spec.fcs_states if not fdm.query_property_catalog(s.derivative)]
        missing += [c.property for c in spec.commands.values() if not fdm.query_property_catalog(c.property)]
        if missing:
            raise FlightvalError(f"aircraft '{spec.name}': its FCS has no property {missing[0]} "
                                 "named in flightval.toml")

    # --- raw properties -------------------------------------------------
    def get(self, prop: str) -> float:
        """Value of a JSBSim property, in the property's own unit."""
        return float(self.fdm.get_property_value(prop))

    def set(self, prop: str, value: float) -> None:
        """Set a JSBSim property, in the property's own unit."""
        self.fdm.set_property_value(prop, float(value))

    # --- FCS --------------------------------------------------------------
    def set_command(self, name: str, value: float) -> None:
        """Set command ``name`` (see the manifest's [commands]) in its unit."""
        self.set(self.spec.commands[name].property, value)

    def command(self, name: str) -> float:
        """Current value of command ``name`` in its unit."""
        return self.get(self.spec.commands[name].property)

    def set_fcs_states(self, values: dict[str, float]) -> None:
        """Set FCS states by name (units as in the manifest)."""
        by_name = {s.name: s for s in self.spec.fcs_states}
        for name, value in values.items():
            self.set(by_name[name].property, value)

    def fcs_states(self) -> dict[str, float]:
        """Every FCS state by name."""
        return {s.name: self.get(s.property) for s in self.spec.fcs_states}

    def fcs_derivatives(self) -> dict[str, float]:
        """Time derivative of every FCS state by name, as the FCS last computed it."""
        return {s.name: self.get(s.derivative) for s in self.spec.fcs_states}

    def set_surface_limits(self, surface: str, *, position_min_rad: float, position_max_rad: float,
                           rate_min_rad_s: float, rate_max_rad_s: float) -> None:
        """Impose position and rate limits on one actuator (a fault is just a limit)."""
        if not (position_min_rad < position_max_rad and rate_min_rad_s < rate_max_rad_s):
            raise FlightvalError(f"surface '{surface}': each lower limit must be below its upper limit")
        limits = self.spec.surfaces[surface].limit_properties(position_min_rad, position_max_rad,
                                                              rate_min_rad_s, rate_max_rad_s)
        for prop, value in limits.items():
            self.set(prop, value)

    def tank_contents_kg(self) -> tuple[float, ...]:
        """Fuel in each tank, kg (the engines burn it as time advances)."""
        count = self.fdm.query_property_catalog("propulsion/tank").count("/contents-lbs")
        return tuple(self.get(f"propulsion/tank[{i}]/contents-lbs") * LB_TO_KG for i in range(count))

    def set_tank_contents_kg(self, contents: tuple[float, ...]) -> None:
        """Refill each tank to ``contents`` kg, so that a replay starts at the trim's mass."""
        for prop, lbs in tank_properties(contents).items():
            self.set(prop, lbs)

    def engine_properties(self) -> dict[str, float]:
        """Every read-write property of every engine, in JSBSim's units: their state (N1, N2 of a turbine).

        JSBSim settles engines only at full throttle when it starts them
        (``propulsion/set-running``); setting these afterwards restores the
        engines as they are now, e.g. settled at the trim throttle.
        """
        catalog = self.fdm.query_property_catalog("propulsion/engine").splitlines()
        names = [line.split(" ")[0] for line in catalog if line.endswith("(RW)")]
        return {name: self.get(name) for name in names if not name.endswith("/set-running")}

    def set_throttle(self, throttle: float) -> None:
        """Set every engine's throttle command (0 to 1)."""
        for prop in self.spec.throttles:
            self.set(prop, throttle)

    # --- rigid body -------------------------------------------------------
    def set_rigid_body(self, state: RigidBodyState) -> None:
        """Load ``state`` into JSBSim's initial conditions (takes effect at :meth:`initialize`).

        Attitude is set before velocities and rates because JSBSim expresses
        the body-axis initial velocities in the attitude already set.
        """
        self.set("ic/phi-rad", state.phi_rad)
        self.set("ic/theta-rad", state.theta_rad)
        self.set("ic/psi-true-rad", state.psi_rad)
        self.set("ic/h-sl-ft", state.altitude_m * M_TO_FT)
        self.set("ic/u-fps", state.u_mps * M_TO_FT)
        self.set("ic/v-fps", state.v_mps * M_TO_FT)
        self.set("ic/w-fps", state.w_mps * M_TO_FT)
        self.set("ic/p-rad_sec", state.p_rad_s)
        self.set("ic/q-rad_sec", state.q_rad_s)
        self.set("ic/r-rad_sec", state.r_rad_s)

    def rigid_body(self) -> RigidBodyState:
        """The airframe's current state."""
        return RigidBodyState(
            altitude_m=self.get("position/h-sl-ft") * FT_TO_M,
            u_mps=self.get("velocities/u-fps") * FT_TO_M,
            v_mps=self.get("velocities/v-fps") * FT_TO_M,
            w_mps=self.get("velocities/w-fps") * FT_TO_M,
            p_rad_s=self.get("velocities/p-rad_sec"),
            q_rad_s=self.get("velocities/q-rad_sec"),
            r_rad_s=self.get("velocities/r-rad_sec"),
            phi_rad=self.get("attitude/phi-rad"),
            theta_rad=self.get("attitude/theta-rad"),
            # JSBSim reports heading in [0, 2 pi); flightval uses (-pi, pi] around north
            psi_rad=math.remainder(self.get("attitude/psi-rad"), 2.0 * math.pi),
        )

    def rigid_body_derivatives(self) -> dict[str, float]:
        """JSBSim's derivatives of the rigid-body state (SI), see RIGID_BODY_DERIVATIVES."""
        return {key: self.get(prop) * factor for key, (prop, factor) in RIGID_BODY_DERIVATIVES.items()}

    def initialize(self) -> None:
        """Apply the initial conditions without advancing time; settle the engines.

        ``run_ic`` evaluates the model with a zero FCS step, so FCS states keep
        the values set and only their derivatives are recomputed. The FCS
        runs before JSBSim computes load factors, hence :meth:`evaluate`.
        """
        self.fdm["propulsion/set-running"] = -1
        self.fdm.run_ic()
        self.fdm.get_propulsion().get_steady_state()
        self.evaluate()

    def evaluate(self) -> None:
        """Recompute every derivative at the state set, without advancing time or settling engines.

        Two zero-step passes: in the first the FCS still reads the previous
        load factors, in the second those of this state.
        """
        self.fdm.run_ic()
        self.fdm.run_ic()

    def step(self, frames: int = 1) -> None:
        """Advance ``frames`` JSBSim frames of :attr:`dt_s` each."""
        run = self.fdm.run
        for _ in range(frames):
            run()

    def jsbsim_airframe_linearization(self) -> tuple[list[str], np.ndarray]:
        """JSBSim's own FGLinearization of the bare airframe at the current state (cross-check).

        Returns its state names and system matrix (JSBSim units). FGLinearization
        leaves the time step at zero; it is restored here.
        """
        linearization = jsbsim.FGLinearization(self.fdm)
        self.fdm.set_dt(self.dt_s)
        return list(linearization.x_names), linearization.system_matrix

    # --- outputs ----------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulation time in s."""
        return self.get("simulation/sim-time-sec")

    def airspeed_mps(self) -> float:
        """True airspeed in m/s."""
        return self.get("velocities/vt-fps") * FT_TO_M

    def alpha_rad(self) -> float:
        """Angle of attack in rad."""
        return self.get("aero/alpha-rad")

    def beta_rad(self) -> float:
        """Sideslip angle in rad."""
        return self.get("aero/beta-rad")

    def load_factors_g(self) -> tuple[float, float]:
        """Lateral and normal load factors (ny, nz) in g, as the FCS measures them."""
        return self.get("accelerations/Ny"), self.get("accelerations/Nz")

    def mass_kg(self) -> float:
        """Current total mass in kg."""
        return self.get("inertia/mass-slugs") * SLUG_TO_KG
