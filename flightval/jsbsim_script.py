"""Standalone replays: a JSBSim root in the run folder and one JSBSim script per formulation.

A script flies its formulation's command profile with JSBSim alone, without
flightval, exactly as :func:`flightval.validate.fly` does::

    jsbsim --root=RUN/jsbsim --simulation-rate=1000 RUN/jsbsim/scripts/<formulation>.xml

or in Python ``fdm = jsbsim.FGFDMExec("RUN/jsbsim")``,
``fdm.load_script("scripts/<formulation>.xml")``, ``fdm.run_ic()``, then
``while fdm.run(): pass``. The root holds:

- ``aircraft/<name>/``: a copy of the aircraft flown (model, systems,
  manifest) and ``flightval_trim.xml``, the initialization file (rigid body
  at the trim);
- ``engine/``: the engine and thruster files the model names, copied from
  JSBSim's library, so that the root needs nothing else;
- ``scripts/<formulation>.xml``: the script. Its ``<run>`` section starts the
  engines and restores them at the trim throttle, refuels the tanks, sets the
  throttle, the FCS commands, the FCS states (integrators, the elevator's
  trim, every actuator at rest) and the scenario's actuator limits;
- ``scripts/<formulation>_<control>_cmd.csv``: the command profile. A JSBSim
  script cannot read a CSV file, so the script embeds the same values as a
  table indexed by the sample number, which one event computes from the
  time (zero-order hold) and a second event looks up.

JSBSim advances its clock before it runs a script's events, so the events
at time t set the command for the frame from t - dt to t: the sample number
is floor((t - dt/2) / T). The frame in which the script reports its end is
still flown, so a script ends at tf - dt to stop exactly at tf.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ElementTree
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from flightval import __version__, runfolder
from flightval.aircraft import AircraftSpec, Simulation, jsbsim_engine_dir, tank_properties
from flightval.errors import FlightvalError
from flightval.runfolder import TimeHistory, refined_from
from flightval.scenario import Scenario
from flightval.trim import TrimPoint
from flightval.units import M_TO_FT, MPS_TO_FPS

#: The initialization file, in the aircraft's folder of the root (JSBSim looks there).
INIT_FILE = "flightval_trim"
#: The script's own property: the sample whose command is being flown.
SAMPLE_PROPERTY = "flightval/replay/sample"
#: What the script logs at every sample, besides the command and the surfaces (JSBSim's units, in the names).
OUTPUT_PROPERTIES = ("attitude/psi-rad", "attitude/phi-rad", "aero/beta-rad", "position/h-sl-ft",
                     "velocities/vt-fps", "accelerations/Ny", "accelerations/Nz")


def _number(value: float) -> str:
    """A float as JSBSim reads it back exactly."""
    if not math.isfinite(value):
        raise FlightvalError(f"cannot write the non-finite value {value} into a JSBSim file")
    return repr(float(value))


def _engine_files(model: Path) -> set[str]:
    """The engine and thruster files an aircraft model names by reference."""
    try:
        tree = ElementTree.parse(model)
    except (OSError, ElementTree.ParseError) as error:
        raise FlightvalError(f"{model}: cannot read the aircraft model ({error})") from None
    return {element.get("file") for tag in ("engine", "thruster") for element in tree.iter(tag)
            if element.get("file")}


def write_jsbsim_root(root: Path, sim: Simulation, start: TrimPoint) -> Path:
    """Make ``root`` a JSBSim root that flies from ``start``: aircraft copy, engine files, initialization file.

    Every file is written atomically (:mod:`flightval.runfolder`).

    Parameters
    ----------
    root : Path
        The folder to fill (created; existing files of the same name are replaced).
    sim : Simulation
        The loaded aircraft (its folder is copied).
    start : TrimPoint
        The replay's start; its rigid body goes into the initialization file.

    Returns
    -------
    Path
        ``root``.
    """
    spec = sim.spec
    aircraft = runfolder.copy_tree(spec.directory, root / "aircraft" / spec.name)
    (root / "engine").mkdir(parents=True, exist_ok=True)
    (root / "scripts").mkdir(exist_ok=True)
    for name in sorted(_engine_files(spec.directory / f"{spec.name}.xml")):
        # JSBSim looks in the aircraft's own Engines/ first (copied with it), then in the engine path
        if (spec.directory / "Engines" / f"{name}.xml").is_file():
            continue
        source = jsbsim_engine_dir() / f"{name}.xml"
        if not source.is_file():
            raise FlightvalError(f"aircraft '{spec.name}' names engine file '{name}', found neither in its "
                                 f"Engines/ nor in {jsbsim_engine_dir()}")
        runfolder.copy_file(source, root / "engine" / source.name)
    body = start.rigid_body
    runfolder.write_text(aircraft / f"{INIT_FILE}.xml", f"""<?xml version="1.0"?>
<!-- The trim of a flightval optimize run (written by flightval {__version__}): straight and level at
     {start.altitude_m:g} m and {start.airspeed_mps:g} m/s. Body rates, engines, fuel, throttle and the FCS
     are set by the scripts in ../../scripts, which use this file. -->
<initialize name="flightval trim">
  <altitudeMSL unit="FT"> {_number(body.altitude_m * M_TO_FT)} </altitudeMSL>
  <phi unit="RAD"> {_number(body.phi_rad)} </phi>
  <theta unit="RAD"> {_number(body.theta_rad)} </theta>
  <psi unit="RAD"> {_number(body.psi_rad)} </psi>
  <ubody unit="FT/SEC"> {_number(body.u_mps * MPS_TO_FPS)} </ubody>
  <vbody unit="FT/SEC"> {_number(body.v_mps * MPS_TO_FPS)} </vbody>
  <wbody unit="FT/SEC"> {_number(body.w_mps * MPS_TO_FPS)} </wbody>
</initialize>
""")
    return root


def start_properties(spec: AircraftSpec, start: TrimPoint, scenario: Scenario,
                     engine_properties: dict[str, float]) -> list[tuple[str, float]]:
    """What a script sets, in this order, to start at ``start`` (JSBSim's units).

    Parameters
    ----------
    spec : AircraftSpec
        The aircraft (its throttle, command, FCS-state and limit properties).
    start : TrimPoint
        The replay's start (:func:`flightval.validate.replay_start`).
    scenario : Scenario
        The actuator limits the script imposes.
    engine_properties : dict
        The engines' state at ``start``: :meth:`flightval.aircraft.Simulation.engine_properties`
        of a simulation put at ``start`` by :func:`flightval.trim.apply_trim`.
        ``propulsion/set-running`` starts the engines, which JSBSim settles
        at full throttle; these values then put them back where flightval
        settled them.

    Returns
    -------
    list of (property, value)
        The body rates last: initial conditions the initialization file format cannot hold.
    """
    properties = [("propulsion/set-running", -1.0), *engine_properties.items(),
                  *tank_properties(start.tank_contents_kg).items()]
    properties += [(prop, start.throttle) for prop in spec.throttles]
    properties += [(spec.commands[name].property, value) for name, value in start.commands.items()]
    properties += [(s.property, start.fcs_states[s.name]) for s in spec.fcs_states]
    for name, lim in scenario.actuators.items():
        properties += spec.surfaces[name].limit_properties(lim.position_min_rad, lim.position_max_rad,
                                                           lim.rate_min_rad_s, lim.rate_max_rad_s).items()
    body = start.rigid_body
    properties += [("ic/p-rad_sec", body.p_rad_s), ("ic/q-rad_sec", body.q_rad_s), ("ic/r-rad_sec", body.r_rad_s)]
    return properties


def _description(name: str, control: str, scenario: Scenario, dt_s: float, profile: str,
                 psi_tf_deg: float | None) -> str:
    """The script's description: what it flies, how to fly it, what flightval's replay gave."""
    expected = (f"flightval's replay of this profile ends at a heading change of {psi_tf_deg:.6f} deg"
                if psi_tf_deg is not None else "flightval's replay of this profile left its envelope")
    base = refined_from(name)
    what = f"formulation '{name}'" if base is None else f"formulation '{base}' refined on the nonlinear aircraft"
    return escape(f'''
    Written by flightval {__version__}: the {control.replace("_", "-")} command of {what} of
    scenario '{scenario.name}', flown open loop from the trim, held over each {scenario.dt_s:g} s sample.
    Fly it with JSBSim alone, from any folder:
      jsbsim --root=ROOT --simulation-rate={1.0 / dt_s:g} ROOT/scripts/{name}.xml
    (ROOT is the folder that holds aircraft/, engine/ and scripts/; without --simulation-rate the
    jsbsim command overrides this script's dt), or in Python:
      fdm = jsbsim.FGFDMExec(ROOT); fdm.load_script("scripts/{name}.xml"); fdm.run_ic()
      while fdm.run(): pass
    The table below is {profile} (JSBSim cannot read a CSV); {expected}.
    JSBSim writes {name}_jsbsim_output.csv into its output folder, one row per sample.
  ''')


def _command_events(control: str, command_property: str, scenario: Scenario, dt_s: float,
                    command_rad: np.ndarray) -> str:
    """The two events of the ``<run>`` section: the sample number from the time, then its command."""
    table = "\n".join(f"            {k:5d} {_number(v)}" for k, v in enumerate(command_rad))
    elapsed = ("<difference> <property> simulation/sim-time-sec </property> "
               f"<value> {_number(dt_s / 2)} </value> </difference>")
    return f"""    <!-- the clock is advanced before the events run: at time t the frame from t - dt to t is flown -->
    <event name="sample of the command profile" continuous="true">
      <condition> simulation/sim-time-sec ge 0.0 </condition>
      <set name="{SAMPLE_PROPERTY}">
        <function>
          <floor>
            <quotient>
              {elapsed}
              <value> {_number(scenario.dt_s)} </value>
            </quotient>
          </floor>
        </function>
      </set>
    </event>
    <event name="{control.replace("_", "-")} command, zero-order hold" continuous="true">
      <condition> simulation/sim-time-sec ge 0.0 </condition>
      <set name="{command_property}">
        <function>
          <table>
            <independentVar lookup="row"> {SAMPLE_PROPERTY} </independentVar>
            <tableData>
{table}
            </tableData>
          </table>
        </function>
      </set>
    </event>
"""


def _script_text(name: str, sim: Simulation, scenario: Scenario, properties: list[tuple[str, float]],
                 command_rad: np.ndarray, profile: str, psi_tf_deg: float | None) -> str:
    """The whole JSBSim script of :func:`write_replay_script`."""
    spec, dt = sim.spec, sim.dt_s
    (control,) = scenario.controls
    command_property = spec.commands[control].property
    run_lines = "\n".join(f"    <property value={quoteattr(_number(v))}> {p} </property>" for p, v in properties)
    logged = [*OUTPUT_PROPERTIES, command_property, *(s.prop("position-rad") for s in spec.surfaces.values())]
    output_lines = "\n".join(f"    <property> {p} </property>" for p in logged)
    return f"""<?xml version="1.0"?>
<runscript name={quoteattr(f"flightval replay: {name}")}>
  <description>{_description(name, control, scenario, dt, profile, psi_tf_deg)}</description>
  <use aircraft={quoteattr(spec.name)} initialize="{INIT_FILE}"/>
  <!-- JSBSim still flies the frame in which the script reports its end: end = tf - dt stops at tf -->
  <run start="0.0" end="{_number(scenario.horizon.final_time_s - dt)}" dt="{_number(dt)}">
    <!-- the start: engines, fuel, throttle, FCS commands and states, actuator limits, body rates -->
{run_lines}
    <property value="0"> {SAMPLE_PROPERTY} </property>

{_command_events(control, command_property, scenario, dt, command_rad)}  </run>
  <output name="{name}_jsbsim_output.csv" type="CSV" rate="{1.0 / scenario.dt_s:g}">
{output_lines}
  </output>
</runscript>
"""


def write_replay_script(root: Path, name: str, sim: Simulation, scenario: Scenario,
                        properties: list[tuple[str, float]], command_rad: np.ndarray,
                        psi_tf_deg: float | None) -> tuple[Path, Path]:
    """Write the JSBSim script that flies ``command_rad`` and the profile CSV it embeds.

    Parameters
    ----------
    root : Path
        A root made by :func:`write_jsbsim_root`.
    name : str
        The formulation; names the files.
    sim : Simulation
        The loaded aircraft (names and frame time).
    scenario : Scenario
        Horizon (tf, dt).
    properties : list
        From :func:`start_properties`.
    command_rad : ndarray
        The absolute command of each sample, rad.
    psi_tf_deg : float or None
        flightval's replay of the same profile, quoted in the script for checking (None: it diverged).

    Returns
    -------
    (Path, Path)
        The script and the profile CSV (a time history of :mod:`flightval.runfolder`, one row per sample).
    """
    (control,) = scenario.controls
    scripts = root / "scripts"
    script, profile = scripts / f"{name}.xml", scripts / f"{name}_{control}_cmd.csv"
    command = np.asarray(command_rad, dtype=float)
    runfolder.write_time_history(profile, TimeHistory(
        {"time": np.arange(len(command)) * scenario.dt_s, f"{control}_cmd": command},
        {"time": "s", f"{control}_cmd": "rad"}))
    runfolder.write_text(script, _script_text(name, sim, scenario, properties, command, profile.name, psi_tf_deg))
    return script, profile
