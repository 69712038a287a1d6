"""JSBSim access: find an aircraft, load it, and read or set its state in SI units.

This is the only module that talks to JSBSim. Everything it returns is in SI
units and radians; JSBSim's imperial units are converted here, with the
factors of :mod:`flightval.units`.

An aircraft is a folder ``<aircraft_dir>/<name>/`` with the JSBSim model
``<name>.xml`` and a manifest ``flightval.toml`` that names the properties of
the flight control system: its commands and the role each plays, its
integrator states, its surfaces, what the trim holds and which states the
lateral problem has (every key is explained in
``aircraft/twin_turboprop/flightval.toml``). This module is the only one that
reads a manifest; every other module takes surface, command and state names
from the :class:`AircraftSpec` it gives. A manifest is checked twice: its
keys when it is read (:func:`load_spec`), every property it names against
the loaded model before flightval sets any (:class:`Simulation`).
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from xml.parsers import expat

import jsbsim
import numpy as np

from flightval.console import c_output_to
from flightval.errors import FlightvalError
from flightval.toml_table import Invalid, Table, one_of
from flightval.units import FPS_TO_MPS, FT_TO_M, LB_TO_KG, M_TO_FT, MPS_TO_FPS, SLUG_TO_KG, lbs_from_kg

#: Where the shipped aircraft live; ``FLIGHTVAL_AIRCRAFT_DIR`` or an explicit
#: ``aircraft_dir`` argument points flightval at a user's own folder instead.
#: In a checkout it is a symlink to the top-level ``aircraft/``, so a checkout,
#: an editable install and a wheel (which holds copies) all find them here.
SHIPPED_AIRCRAFT_DIR = Path(__file__).resolve().parent / "shipped_aircraft"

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
    "h_dot": ("velocities/h-dot-fps", FPS_TO_MPS),
}


#: The manifest in each aircraft's folder.
MANIFEST = "flightval.toml"

#: What flightval does with an FCS command (a manifest command's ``role``), and
#: the unit that role's command must have. Each role is played by one command.
ROLE_UNITS = {
    # the roll-angle command: the one the optimizer chooses; 0 at trim
    "roll_angle": "rad",
    # held at the scenario's fixed_commands.lateral_load_factor_g; 0 at trim
    "lateral_load_factor": "g",
    # held at the scenario's fixed_commands.normal_load_factor_g; the trim sets it to the load factor flown
    "normal_load_factor": "g",
}
#: Units an integrator state may have (each has a finite-difference step in flightval.linearize).
INTEGRATOR_UNITS = ("rad", "rad/s", "g")
#: The properties of a surface under its manifest prefix, and whether flightval sets
#: them (True) or only reads them. Systems/actuators.xml of twin_turboprop defines them.
SURFACE_PROPERTIES = {
    "position-rad": True, "rate-rad_s": True, "position-dot-rad_s": False, "rate-dot-rad_s2": False,
    "cmd-rad": False, "position-min-rad": True, "position-max-rad": True, "rate-min-rad_s": True,
    "rate-max-rad_s": True, "natural-frequency-rad_s": False, "damping-ratio": False,
}

_MANIFEST_KEYS = ("jsbsim_dt_s", "commands", "integrators", "surfaces", "trim", "lateral")
#: The manifest's key naming the point mass of the model's ``mass_balance`` a Monte Carlo draw loads
#: (flightval.perturbations); optional: an aircraft without it flies every draw but a payload.
PAYLOAD_KEY = "payload_point_mass"
_COMMAND_KEYS = ("property", "unit", "role")
_INTEGRATOR_KEYS = ("name", "property", "derivative", "unit")
_TRIM_KEYS = ("elevator_surface", "elevator_integrator", "throttles")
_LATERAL_KEYS = ("surfaces", "integrators")
#: Top-level model elements that load a system file. JSBSim looks for the file in the
#: aircraft's folder, then in its Systems/ (FGFCS::FindFullPathName; the systems path
#: Simulation gives it is Systems/ too), adding ".xml" to a name without it.
_SYSTEM_ELEMENTS = ("system", "autopilot", "flight_control")


#: A surface's FCS states are named ``<surface>_position`` (rad) and ``<surface>_rate`` (rad/s).
POSITION_SUFFIX, RATE_SUFFIX = "_position", "_rate"


def position_state(surface: str) -> str:
    """Name of ``surface``'s position state (rad)."""
    return surface + POSITION_SUFFIX


def rate_state(surface: str) -> str:
    """Name of ``surface``'s rate state (rad/s)."""
    return surface + RATE_SUFFIX


def command_signal(surface: str) -> str:
    """Name of the model output that is ``surface``'s actuator command (rad)."""
    return f"{surface}_command"


def surface_of_state(state: str) -> str | None:
    """The surface whose position or rate ``state`` is, or None for any other state."""
    for suffix in (POSITION_SUFFIX, RATE_SUFFIX):
        if state.endswith(suffix) and state != suffix:
            return state[: -len(suffix)]
    return None


@dataclass(frozen=True)
class Command:
    """An input of the FCS: a pilot or guidance command."""

    name: str
    property: str
    unit: str


@dataclass(frozen=True)
class CommandRoles:
    """Which command (a name of the manifest's [commands]) plays each role; see :data:`ROLE_UNITS`."""

    roll_angle: str
    lateral_load_factor: str
    normal_load_factor: str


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

    All its properties live under ``prefix`` (e.g. ``fcs/aileron-left``),
    named as :data:`SURFACE_PROPERTIES` lists.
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
            FcsState(position_state(self.name), self.prop("position-rad"), self.prop("position-dot-rad_s"), "rad"),
            FcsState(rate_state(self.name), self.prop("rate-rad_s"), self.prop("rate-dot-rad_s2"), "rad/s"),
        )


@dataclass(frozen=True)
class AircraftSpec:
    """What flightval knows about an aircraft: where its model is and how its FCS is wired (its manifest).

    ``roles`` says which command is the optimizer's control and which are
    held; the trim holds the elevator deflection in
    ``trim_elevator_integrator`` and ``trim_elevator_surface``;
    ``lateral_surfaces`` and ``lateral_integrators`` are the FCS states of
    the lateral problem; ``payload_point_mass`` names the point mass a
    Monte Carlo payload loads (the manifest's :data:`PAYLOAD_KEY`; None
    without one).
    """

    name: str
    directory: Path
    jsbsim_dt_s: float
    commands: dict[str, Command]
    roles: CommandRoles
    integrators: tuple[FcsState, ...]
    surfaces: dict[str, Surface]
    trim_elevator_surface: str
    trim_elevator_integrator: str
    throttles: tuple[str, ...]
    lateral_surfaces: tuple[str, ...]
    lateral_integrators: tuple[str, ...]
    payload_point_mass: str | None = None

    @property
    def manifest(self) -> Path:
        """The manifest file."""
        return self.directory / MANIFEST

    @property
    def model_file(self) -> Path:
        """The JSBSim model, ``<name>.xml``."""
        return self.directory / f"{self.name}.xml"

    @property
    def fcs_states(self) -> tuple[FcsState, ...]:
        """Every FCS state: the integrators, then position and rate of each surface."""
        surface_states = tuple(s for surface in self.surfaces.values() for s in surface.states)
        return self.integrators + surface_states

    def named_properties(self) -> list[tuple[str, str, bool]]:
        """Every JSBSim property the manifest names: (its manifest key, the property, whether flightval sets it)."""
        named = [(f"commands.{c.name}.property", c.property, True) for c in self.commands.values()]
        for i, state in enumerate(self.integrators):
            named += [(f"integrators[{i}].property", state.property, True),
                      (f"integrators[{i}].derivative", state.derivative, False)]
        named += [(f"surfaces.{surface.name}", surface.prop(suffix), written)
                  for surface in self.surfaces.values() for suffix, written in SURFACE_PROPERTIES.items()]
        named += [(f"trim.throttles[{i}]", prop, True) for i, prop in enumerate(self.throttles)]
        return named


def tank_properties(contents_kg: tuple[float, ...]) -> dict[str, float]:
    """The JSBSim properties, with their values in lbs, that hold ``contents_kg`` in each tank."""
    return {f"propulsion/tank[{i}]/contents-lbs": lbs_from_kg(kg) for i, kg in enumerate(contents_kg)}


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
                  if (p / f"{p.name}.xml").is_file() and (p / MANIFEST).is_file())


def load_spec(name: str, directory: str | os.PathLike | None = None) -> AircraftSpec:
    """Read and check the manifest of aircraft ``name`` (its properties are checked when JSBSim loads it).

    Parameters
    ----------
    name : str
        Folder name of the aircraft, e.g. ``"twin_turboprop"``.
    directory : path, optional
        Folder that holds aircraft; see :func:`aircraft_dir`.

    Raises
    ------
    FlightvalError
        Unknown aircraft, or a manifest with a missing, unknown or malformed
        key: one line naming the file and the key.
    """
    root = aircraft_dir(directory)
    folder = root / name
    manifest = folder / MANIFEST
    if not (folder / f"{name}.xml").is_file() or not manifest.is_file():
        known = ", ".join(available_aircraft(root)) or "none"
        raise FlightvalError(
            f"unknown aircraft '{name}' in {root} (available: {known}); "
            f"an aircraft is a folder NAME/ with NAME.xml and {MANIFEST}")
    # absolute: JSBSim resolves a relative aircraft path against its own root, not the working folder
    folder = folder.resolve()
    manifest = folder / MANIFEST
    try:
        with manifest.open("rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as error:
        raise FlightvalError(f"{manifest}: invalid TOML: {error}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise FlightvalError(f"{manifest}: cannot read the manifest ({error})") from None
    try:
        return _read_manifest(Table(data, "", _MANIFEST_KEYS, optional=(PAYLOAD_KEY,)), name, folder)
    except Invalid as issue:
        raise FlightvalError(f"{manifest}: {issue}") from None


def _read_manifest(top: Table, name: str, folder: Path) -> AircraftSpec:
    # read in the order of the file, so the first problem in it is the one reported
    jsbsim_dt_s = top.positive("jsbsim_dt_s")
    commands, roles = _read_commands(top.table("commands", None, what="command"))
    integrators = tuple(FcsState(t.name("name"), t.string("property"), t.string("derivative"),
                                 t.choice("unit", INTEGRATOR_UNITS))
                        for t in top.tables("integrators", _INTEGRATOR_KEYS))
    if not integrators:
        raise Invalid("integrators: none given; the trim needs at least the elevator's ([[integrators]])")
    s = top.table("surfaces", None, what="surface")
    surfaces = {key: Surface(key, s.string(key).rstrip("/")) for key in s.data}
    if not surfaces:
        raise Invalid('surfaces: none given; name each surface with its property prefix (aileron = "fcs/aileron")')
    state_names = [i.name for i in integrators] + [s.name for v in surfaces.values() for s in v.states]
    for i, state in enumerate(integrators):
        if state_names.count(state.name) > 1:
            raise Invalid(f'integrators[{i}].name: "{state.name}" names another FCS state too '
                          "(each integrator and each <surface>_position, <surface>_rate needs its own name)")
    integrator_names = tuple(i.name for i in integrators)
    trim = top.table("trim", _TRIM_KEYS)
    lateral = top.table("lateral", _LATERAL_KEYS)
    spec = AircraftSpec(
        name=name, directory=folder, jsbsim_dt_s=jsbsim_dt_s, commands=commands, roles=roles,
        integrators=integrators, surfaces=surfaces,
        trim_elevator_surface=trim.choice("elevator_surface", tuple(surfaces)),
        trim_elevator_integrator=trim.choice("elevator_integrator", integrator_names),
        throttles=trim.strings("throttles"),
        lateral_surfaces=lateral.choices("surfaces", tuple(surfaces)),
        lateral_integrators=lateral.choices("integrators", integrator_names),
        payload_point_mass=top.string(PAYLOAD_KEY) if PAYLOAD_KEY in top.data else None)
    if not spec.lateral_surfaces:
        raise Invalid("lateral.surfaces: none given; the lateral problem needs the surfaces whose saturation it models")
    return spec


def _read_commands(table: Table) -> tuple[dict[str, Command], CommandRoles]:
    """The manifest's [commands] and which of them plays each role (each role exactly once)."""
    commands, roles = {}, {}
    for key in table.data:
        t = table.table(key, _COMMAND_KEYS)
        prop = t.string("property")
        role = t.choice("role", tuple(ROLE_UNITS))
        if role in roles:
            raise Invalid(f'{t.where("role")}: commands.{roles[role]} has the role "{role}" already; '
                          "each role is one command's")
        commands[key] = Command(key, prop, t.choice("unit", (ROLE_UNITS[role],)))
        roles[role] = key
    for role in ROLE_UNITS:
        if role not in roles:
            raise Invalid(f'commands: no command has role = "{role}" (each of {one_of(ROLE_UNITS)} '
                          "needs one command)")
    return commands, CommandRoles(**roles)


def _top_level_file_references(path: Path) -> list[tuple[str, str, int]]:
    """(tag, file attribute, line) of each top-level element of XML file ``path`` that names a file.

    Raises
    ------
    FlightvalError
        ``path`` unreadable or not well-formed XML: its line, once.
    """
    parser = expat.ParserCreate()
    references, depth = [], 0

    def start(tag, attributes):
        nonlocal depth
        if depth == 1 and "file" in attributes:
            references.append((tag, attributes["file"], parser.CurrentLineNumber))
        depth += 1

    def end(tag):
        nonlocal depth
        depth -= 1

    parser.StartElementHandler, parser.EndElementHandler = start, end
    try:
        parser.Parse(path.read_bytes(), True)
    except OSError as error:
        raise FlightvalError(f"{path}: cannot read the aircraft file ({error.strerror})") from None
    except expat.ExpatError as error:
        raise FlightvalError(f"{path}, line {error.lineno}: broken XML ({expat.ErrorString(error.code)}); "
                             "JSBSim cannot load the aircraft until the file is fixed") from None
    return references


def check_model_files(spec: AircraftSpec) -> None:
    """Check that the model and every system file it loads exist and are well-formed XML, before JSBSim reads them.

    JSBSim reports a broken file with a long traceback; this says which file
    and line, once.

    Raises
    ------
    FlightvalError
        A file that is not well-formed XML, or a system file the model names that is not there.
    """
    for tag, file, line in _top_level_file_references(spec.model_file):
        if tag not in _SYSTEM_ELEMENTS:
            continue
        filename = file if file.endswith(".xml") else f"{file}.xml"
        candidates = [spec.directory / filename, spec.directory / "Systems" / filename]
        found = next((path for path in candidates if path.is_file()), None)
        if found is None:
            raise FlightvalError(f'{spec.model_file}, line {line}: <{tag} file="{file}"> names no file '
                                 f"(looked for {' and '.join(map(str, candidates))})")
        _top_level_file_references(found)


def _check_properties(spec: AircraftSpec, fdm: jsbsim.FGFDMExec) -> None:
    """Check every property the manifest names against those the loaded model defines (JSBSim's catalog).

    JSBSim creates any property it is asked to set, so a misspelt name would
    otherwise be accepted and act on nothing. Run right after loading,
    before anything is set.
    """
    access = {}
    for line in fdm.query_property_catalog("").splitlines():
        name, _, mode = line.rpartition(" (")
        access[name] = mode
    for key, prop, written in spec.named_properties():
        # the catalog names element 0 of an indexed property without its index
        mode = access.get(re.sub(r"\[0\](?=/|$)", "", prop))
        if mode is None:
            raise FlightvalError(f"{spec.manifest}: {key}: aircraft '{spec.name}' defines no property "
                                 f"'{prop}' (check the name against {spec.model_file.name} and Systems/)")
        if written and "W" not in mode:
            raise FlightvalError(f"{spec.manifest}: {key}: property '{prop}' of aircraft '{spec.name}' is "
                                 "read-only, but flightval sets it")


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


@dataclass(frozen=True)
class SavedState:
    """Everything a flight continues from at one instant, read by :meth:`Simulation.save_state`.

    The airframe (SI, rad; ``psi_rad`` in (-pi, pi]), its geocentric
    position (rad), every FCS state and command (their manifest units), the
    throttle commands, every read-write engine property (JSBSim's units:
    N1, N2, ...) and the fuel in each tank (kg).
    """

    rigid_body: RigidBodyState
    latitude_rad: float
    longitude_rad: float
    fcs_states: dict[str, float]
    commands: dict[str, float]
    throttles: tuple[float, ...]
    engines: dict[str, float]
    tank_contents_kg: tuple[float, ...]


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
        check_model_files(spec)
        jsbsim.FGJSBBase().debug_lvl = 0
        with c_output_to("devnull"):
            fdm = jsbsim.FGFDMExec(None)
            fdm.set_debug_level(0)
            fdm.set_aircraft_path(str(spec.directory.parent))
            fdm.set_engine_path(str(jsbsim_engine_dir()))
            fdm.set_systems_path(str(spec.directory / "Systems"))
            fdm.set_dt(self.dt_s)
            try:
                loaded = fdm.load_model(spec.name)
            except jsbsim.BaseError as error:
                raise FlightvalError(f"JSBSim could not load aircraft '{spec.name}' from {spec.directory}: "
                                     f"{' '.join(str(error).split())}") from None
        if not loaded:
            raise FlightvalError(f"JSBSim could not load aircraft '{spec.name}' from {spec.directory}")
        self.fdm = fdm
        _check_properties(spec, fdm)
        # JSBSim names a landing gear's contact points gear/unit[i]/, other contact points contact/unit[i]/
        self._contact_heights = [line.split(" ")[0] for line in fdm.query_property_catalog("/AGL-ft").splitlines()
                                 if line.startswith(("gear/", "contact/"))]
        catalog = fdm.query_property_catalog("propulsion/engine").splitlines()
        self._engine_property_names = [line.split(" ")[0] for line in catalog if line.endswith("(RW)")
                                       and not line.split(" ")[0].endswith("/set-running")]
        self._settled_engines: dict[str, float] | None = None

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

    def surface_limits(self, surface: str) -> dict[str, float]:
        """The limit properties of ``surface`` now, with their values (rad, rad/s): what
        :meth:`set_surface_limits` sets, as :meth:`Surface.limit_properties` names them."""
        return {prop: self.get(prop) for prop in self.spec.surfaces[surface].limit_properties(0.0, 0.0, 0.0, 0.0)}

    def tank_contents_kg(self) -> tuple[float, ...]:
        """Fuel in each tank, kg (the engines burn it as time advances)."""
        count = self.fdm.query_property_catalog("propulsion/tank").count("/contents-lbs")
        return tuple(self.get(f"propulsion/tank[{i}]/contents-lbs") * LB_TO_KG for i in range(count))

    def set_tank_contents_kg(self, contents: tuple[float, ...]) -> None:
        """Refill each tank to ``contents`` kg, so that a replay starts at the trim's mass."""
        for prop, lbs in tank_properties(contents).items():
            self.set(prop, lbs)

    def engine_properties(self) -> dict[str, float]:
        """The engines' state as the last :meth:`initialize` settled it, in JSBSim's units.

        Every read-write property of every engine (N1, N2 of a turbine),
        recorded by :meth:`initialize` once the engines were settled at the
        throttle then set; steps taken since do not change it. JSBSim settles
        engines only at full throttle when it starts them
        (``propulsion/set-running``); setting these afterwards restores the
        engines as :meth:`initialize` left them.

        Raises
        ------
        RuntimeError
            :meth:`initialize` has not run on this instance yet.
        """
        if self._settled_engines is None:
            raise RuntimeError("Simulation.engine_properties: no engine has been settled yet; call initialize() "
                               "(flightval.trim.apply_trim does) first")
        return dict(self._settled_engines)

    def set_throttle(self, throttle: float) -> None:
        """Set every engine's throttle command (0 to 1)."""
        for prop in self.spec.throttles:
            self.set(prop, throttle)

    # --- ground -----------------------------------------------------------
    def terrain_elevation_m(self) -> float:
        """Elevation of the terrain below the aircraft above sea level, m."""
        return self.get("position/terrain-elevation-asl-ft") * FT_TO_M

    def set_terrain_elevation_m(self, elevation_m: float) -> None:
        """Move the terrain to ``elevation_m`` above sea level, m (the atmosphere stays where it is)."""
        self.set("ic/terrain-elevation-ft", elevation_m * M_TO_FT)
        self.set("position/terrain-elevation-asl-ft", elevation_m * M_TO_FT)

    def gear_clearance_m(self) -> float | None:
        """Height above the terrain of the lowest contact point (landing gear or structure), m.

        As JSBSim computed it at the last evaluation, from the contact
        points' locations and the attitude; zero (JSBSim reads no depth) once
        a contact point touches the ground, and JSBSim applies ground
        reactions. None for an aircraft without contact points.
        """
        if not self._contact_heights:
            return None
        return min(self.get(prop) for prop in self._contact_heights) * FT_TO_M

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
        self.set("ic/u-fps", state.u_mps * MPS_TO_FPS)
        self.set("ic/v-fps", state.v_mps * MPS_TO_FPS)
        self.set("ic/w-fps", state.w_mps * MPS_TO_FPS)
        self.set("ic/p-rad_sec", state.p_rad_s)
        self.set("ic/q-rad_sec", state.q_rad_s)
        self.set("ic/r-rad_sec", state.r_rad_s)

    def rigid_body(self) -> RigidBodyState:
        """The airframe's current state."""
        return RigidBodyState(
            altitude_m=self.get("position/h-sl-ft") * FT_TO_M,
            u_mps=self.get("velocities/u-fps") * FPS_TO_MPS,
            v_mps=self.get("velocities/v-fps") * FPS_TO_MPS,
            w_mps=self.get("velocities/w-fps") * FPS_TO_MPS,
            p_rad_s=self.get("velocities/p-rad_sec"),
            q_rad_s=self.get("velocities/q-rad_sec"),
            r_rad_s=self.get("velocities/r-rad_sec"),
            phi_rad=self.get("attitude/phi-rad"),
            theta_rad=self.get("attitude/theta-rad"),
            # JSBSim reports heading in [0, 2 pi); flightval uses (-pi, pi] around north
            psi_rad=math.remainder(self.get("attitude/psi-rad"), 2.0 * math.pi),
        )

    def initial_position(self) -> tuple[float, float]:
        """Geocentric latitude and longitude (rad) the next :meth:`initialize` or :meth:`evaluate` starts from."""
        return self.get("ic/lat-gc-rad"), self.get("ic/long-gc-rad")

    def set_initial_position(self, latitude_rad: float, longitude_rad: float) -> None:
        """Set where the next :meth:`initialize` or :meth:`evaluate` starts (geocentric, rad); the trim leaves it
        alone, so whoever moves it for one state puts it back (gravity depends on the latitude)."""
        self.set("ic/lat-gc-rad", latitude_rad)
        self.set("ic/long-gc-rad", longitude_rad)

    def save_state(self) -> SavedState:
        """The state a flight continues from (see :class:`SavedState`), read now; :meth:`restore_state` sets it back."""
        return SavedState(
            rigid_body=self.rigid_body(), latitude_rad=self.get("position/lat-gc-rad"),
            longitude_rad=self.get("position/long-gc-rad"), fcs_states=self.fcs_states(),
            commands={name: self.command(name) for name in self.spec.commands},
            throttles=tuple(self.get(prop) for prop in self.spec.throttles),
            engines={name: self.get(name) for name in self._engine_property_names},
            tank_contents_kg=self.tank_contents_kg())

    def restore_state(self, state: SavedState) -> None:
        """Put JSBSim back at ``state`` without advancing time, every derivative recomputed there.

        Position before the airframe, since JSBSim keeps the altitude when the
        latitude changes; the engines are set on both sides of the zero-step
        passes, which must not settle them elsewhere. Stepping on from here
        flies what the saved flight flew, up to the restart of JSBSim's
        multistep integrators (measured 1e-8 rad/s over one 0.02 s sample of
        the reference).
        """
        self.set_tank_contents_kg(state.tank_contents_kg)
        for prop, value in zip(self.spec.throttles, state.throttles):
            self.set(prop, value)
        for name, value in state.commands.items():
            self.set_command(name, value)
        self.set_initial_position(state.latitude_rad, state.longitude_rad)
        self.set_rigid_body(state.rigid_body)
        self.set_fcs_states(state.fcs_states)
        for name, value in state.engines.items():
            self.set(name, value)
        self.evaluate()
        for name, value in state.engines.items():
            self.set(name, value)

    def rigid_body_derivatives(self) -> dict[str, float]:
        """JSBSim's derivatives of the rigid-body state (SI), see RIGID_BODY_DERIVATIVES."""
        return {key: self.get(prop) * factor for key, (prop, factor) in RIGID_BODY_DERIVATIVES.items()}

    def initialize(self) -> None:
        """Apply the initial conditions without advancing time; settle the engines.

        ``run_ic`` evaluates the model with a zero FCS step, so FCS states keep
        the values set and only their derivatives are recomputed. The FCS
        runs before JSBSim computes load factors, hence :meth:`evaluate`.
        The settled engines are recorded for :meth:`engine_properties`.
        """
        self.fdm["propulsion/set-running"] = -1
        self.fdm.run_ic()
        self.fdm.get_propulsion().get_steady_state()
        self.evaluate()
        self._settled_engines = {name: self.get(name) for name in self._engine_property_names}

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
        return self.get("velocities/vt-fps") * FPS_TO_MPS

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
