<?xml version="1.0"?>
<!--
  Inner-loop controller of flightval's test aircraft single_aileron: the twin
  turboprop's (aircraft/twin_turboprop/Systems/inner-loops.xml), the same
  file but for this comment. Three linear loops that turn a roll-angle
  command and two load-factor commands into surface
  commands. Every gain is a property, so that a user or a test can change it
  without editing Python.

  Each integrator is an explicit state: a property S with its derivative
  S-dot, integrated here with simulation/channel-dt. A component reads its
  own output of the previous frame, so during run_ic (channel-dt = 0) the
  state keeps the value Python set and only its derivative is recomputed;
  that is what the trim and the linearization rely on. Integrator states
  are kept in the units of the surface command they feed (rad).

  Loops:
    roll     aileron cmd  = Kphi (phi_c - phi) + I_roll - Kp p,
             dI_roll/dt   = Ki_phi (phi_c - phi)
    lateral  rudder cmd   = Kny (ny - ny_c) + I_lat + Kr r,
             dI_lat/dt    = Ki_ny (ny - ny_c)
    normal   elevator cmd = Knz (nz - nz_c) + I_norm + Kq q,
             dI_norm/dt   = Ki_nz (nz - nz_c)
  The one aileron receives the roll loop's command.
-->
<system name="inner-loops">
  <property value="0.0">fcs/roll-angle-cmd-rad</property>
  <property value="0.0">fcs/lateral-load-factor-cmd-g</property>
  <property value="1.0">fcs/normal-load-factor-cmd-g</property>

  <property value="0.70">fcs/roll-loop/roll-angle-gain</property>
  <property value="0.03">fcs/roll-loop/integral-gain-1_s</property>
  <property value="0.20">fcs/roll-loop/roll-rate-gain-s</property>

  <property value="2.0">fcs/lateral-loop/load-factor-gain-rad_g</property>
  <property value="2.0">fcs/lateral-loop/integral-gain-rad_gs</property>
  <property value="0.5">fcs/lateral-loop/yaw-rate-gain-s</property>

  <property value="0.05">fcs/normal-loop/load-factor-gain-rad_g</property>
  <property value="0.20">fcs/normal-loop/integral-gain-rad_gs</property>
  <property value="0.40">fcs/normal-loop/pitch-rate-gain-s</property>

  <channel name="roll-loop">
    <summer name="fcs/roll-loop/roll-error-rad">
      <input>fcs/roll-angle-cmd-rad</input>
      <input>-attitude/phi-rad</input>
    </summer>
    <fcs_function name="fcs/roll-loop/integrator-dot-rad_s">
      <function>
        <product>
          <property>fcs/roll-loop/integral-gain-1_s</property>
          <property>fcs/roll-loop/roll-error-rad</property>
        </product>
      </function>
    </fcs_function>
    <fcs_function name="fcs/roll-loop/integrator-rad">
      <function>
        <sum>
          <property>fcs/roll-loop/integrator-rad</property>
          <product>
            <property>simulation/channel-dt</property>
            <property>fcs/roll-loop/integrator-dot-rad_s</property>
          </product>
        </sum>
      </function>
    </fcs_function>
    <fcs_function name="fcs/roll-loop/aileron-cmd-rad">
      <function>
        <sum>
          <product>
            <property>fcs/roll-loop/roll-angle-gain</property>
            <property>fcs/roll-loop/roll-error-rad</property>
          </product>
          <property>fcs/roll-loop/integrator-rad</property>
          <product>
            <value>-1.0</value>
            <property>fcs/roll-loop/roll-rate-gain-s</property>
            <property>velocities/p-rad_sec</property>
          </product>
        </sum>
      </function>
    </fcs_function>
  </channel>

  <channel name="lateral-loop">
    <summer name="fcs/lateral-loop/load-factor-error-g">
      <input>accelerations/Ny</input>
      <input>-fcs/lateral-load-factor-cmd-g</input>
    </summer>
    <fcs_function name="fcs/lateral-loop/integrator-dot-rad_s">
      <function>
        <product>
          <property>fcs/lateral-loop/integral-gain-rad_gs</property>
          <property>fcs/lateral-loop/load-factor-error-g</property>
        </product>
      </function>
    </fcs_function>
    <fcs_function name="fcs/lateral-loop/integrator-rad">
      <function>
        <sum>
          <property>fcs/lateral-loop/integrator-rad</property>
          <product>
            <property>simulation/channel-dt</property>
            <property>fcs/lateral-loop/integrator-dot-rad_s</property>
          </product>
        </sum>
      </function>
    </fcs_function>
    <fcs_function name="fcs/lateral-loop/rudder-cmd-rad">
      <function>
        <sum>
          <product>
            <property>fcs/lateral-loop/load-factor-gain-rad_g</property>
            <property>fcs/lateral-loop/load-factor-error-g</property>
          </product>
          <property>fcs/lateral-loop/integrator-rad</property>
          <product>
            <property>fcs/lateral-loop/yaw-rate-gain-s</property>
            <property>velocities/r-rad_sec</property>
          </product>
        </sum>
      </function>
    </fcs_function>
  </channel>

  <channel name="normal-loop">
    <summer name="fcs/normal-loop/load-factor-error-g">
      <input>accelerations/Nz</input>
      <input>-fcs/normal-load-factor-cmd-g</input>
    </summer>
    <fcs_function name="fcs/normal-loop/integrator-dot-rad_s">
      <function>
        <product>
          <property>fcs/normal-loop/integral-gain-rad_gs</property>
          <property>fcs/normal-loop/load-factor-error-g</property>
        </product>
      </function>
    </fcs_function>
    <fcs_function name="fcs/normal-loop/integrator-rad">
      <function>
        <sum>
          <property>fcs/normal-loop/integrator-rad</property>
          <product>
            <property>simulation/channel-dt</property>
            <property>fcs/normal-loop/integrator-dot-rad_s</property>
          </product>
        </sum>
      </function>
    </fcs_function>
    <fcs_function name="fcs/normal-loop/elevator-cmd-rad">
      <function>
        <sum>
          <product>
            <property>fcs/normal-loop/load-factor-gain-rad_g</property>
            <property>fcs/normal-loop/load-factor-error-g</property>
          </product>
          <property>fcs/normal-loop/integrator-rad</property>
          <product>
            <property>fcs/normal-loop/pitch-rate-gain-s</property>
            <property>velocities/q-rad_sec</property>
          </product>
        </sum>
      </function>
    </fcs_function>
  </channel>
</system>
