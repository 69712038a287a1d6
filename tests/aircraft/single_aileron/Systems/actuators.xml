<?xml version="1.0"?>
<!--
  Surface actuators of flightval's test aircraft single_aileron: the twin
  turboprop's (aircraft/twin_turboprop/Systems/actuators.xml) with its left
  aileron's channel renamed to the one symmetric aileron (fcs/aileron) and
  its right aileron's channel removed. Aileron, rudder and elevator, each a
  second-order servo
      d2p/dt2 = wn^2 (cmd - p) - 2 zeta wn dp/dt      (unit DC gain, ka = wn^2)
  with position and rate limits. The three channels are identical but for
  their names, command source and default limits.

  States, explicit and settable from Python (they read their own value of
  the previous frame): fcs/<surface>/position-rad and fcs/<surface>/rate-rad_s.
  Their unsaturated time derivatives are fcs/<surface>/position-dot-rad_s and
  fcs/<surface>/rate-dot-rad_s2; the linearization reads exactly these.

  Parameters, properties so that a scenario can impose a fault at run time:
  natural-frequency-rad_s, damping-ratio (below 1), position-min-rad,
  position-max-rad, rate-min-rad_s, rate-max-rad_s.

  Update over one frame of length dt = simulation/channel-dt, the exact
  discrete actuator rule of docs/design.md:
    1. free prediction (p~, v~): the exact zero-order-hold solution of the
       linear servo over dt, so an unsaturated response has no
       integration error;
    2. v+ = clip(v~, rate-min, rate-max); where the rate limit cuts, the
       position follows the limited rate instead: p~ = p + dt (v + v+) / 2,
       so a slewing surface moves at exactly its rate limit;
    3. if p~ <= position-min and v+ <= 0: p+ = position-min, v+ = 0
       else if p~ >= position-max and v+ >= 0: p+ = position-max, v+ = 0
       else p+ = clip(p~, position-min, position-max).
  The rate is a clipped state, never an internal unlimited one, so nothing
  winds up. With dt = 0 (run_ic, trim) the update is the identity: states
  keep what Python set and only the derivatives are recomputed.
-->
<system name="actuators">

  <property value="40.0">fcs/aileron/natural-frequency-rad_s</property>
  <property value="0.707">fcs/aileron/damping-ratio</property>
  <property value="-0.3490658503988659">fcs/aileron/position-min-rad</property>
  <property value="0.3490658503988659">fcs/aileron/position-max-rad</property>
  <property value="-0.6981317007977318">fcs/aileron/rate-min-rad_s</property>
  <property value="0.6981317007977318">fcs/aileron/rate-max-rad_s</property>

  <channel name="aileron-actuator">
    <summer name="fcs/aileron/cmd-rad">
      <input>fcs/roll-loop/aileron-cmd-rad</input>
    </summer>
    <fcs_function name="fcs/aileron/rate-dot-rad_s2">
      <function>
        <difference>
          <product>
            <property>fcs/aileron/natural-frequency-rad_s</property> <property>fcs/aileron/natural-frequency-rad_s</property>
            <difference> <property>fcs/aileron/cmd-rad</property> <property>fcs/aileron/position-rad</property> </difference>
          </product>
          <product>
            <value>2.0</value>
            <property>fcs/aileron/damping-ratio</property> <property>fcs/aileron/natural-frequency-rad_s</property>
            <property>fcs/aileron/rate-rad_s</property>
          </product>
        </difference>
      </function>
    </fcs_function>
    <fcs_function name="fcs/aileron/position-dot-rad_s">
      <function> <property>fcs/aileron/rate-rad_s</property> </function>
    </fcs_function>

    <!-- exact zero-order-hold transition of the linear servo over dt -->
    <fcs_function name="fcs/aileron/decay-rate-1_s">
      <function> <product> <property>fcs/aileron/damping-ratio</property> <property>fcs/aileron/natural-frequency-rad_s</property> </product> </function>
    </fcs_function>
    <fcs_function name="fcs/aileron/damped-frequency-rad_s">
      <function>
        <product>
          <property>fcs/aileron/natural-frequency-rad_s</property>
          <pow>
            <difference> <value>1.0</value> <product> <property>fcs/aileron/damping-ratio</property> <property>fcs/aileron/damping-ratio</property> </product> </difference>
            <value>0.5</value>
          </pow>
        </product>
      </function>
    </fcs_function>
    <fcs_function name="fcs/aileron/step-decay">
      <function>
        <exp> <product> <value>-1.0</value> <property>fcs/aileron/decay-rate-1_s</property> <property>simulation/channel-dt</property> </product> </exp>
      </function>
    </fcs_function>
    <fcs_function name="fcs/aileron/step-cos">
      <function> <cos> <product> <property>fcs/aileron/damped-frequency-rad_s</property> <property>simulation/channel-dt</property> </product> </cos> </function>
    </fcs_function>
    <fcs_function name="fcs/aileron/step-sin-over-wd-s">
      <function>
        <quotient>
          <sin> <product> <property>fcs/aileron/damped-frequency-rad_s</property> <property>simulation/channel-dt</property> </product> </sin>
          <property>fcs/aileron/damped-frequency-rad_s</property>
        </quotient>
      </function>
    </fcs_function>
    <fcs_function name="fcs/aileron/position-free-rad">
      <description>p + (1 - Phi11) (cmd - p) + Phi12 v, Phi11 = e (c + sigma s/wd), Phi12 = e s/wd</description>
      <function>
        <sum>
          <property>fcs/aileron/position-rad</property>
          <product>
            <difference>
              <value>1.0</value>
              <product>
                <property>fcs/aileron/step-decay</property>
                <sum> <property>fcs/aileron/step-cos</property> <product> <property>fcs/aileron/decay-rate-1_s</property> <property>fcs/aileron/step-sin-over-wd-s</property> </product> </sum>
              </product>
            </difference>
            <difference> <property>fcs/aileron/cmd-rad</property> <property>fcs/aileron/position-rad</property> </difference>
          </product>
          <product> <property>fcs/aileron/step-decay</property> <property>fcs/aileron/step-sin-over-wd-s</property> <property>fcs/aileron/rate-rad_s</property> </product>
        </sum>
      </function>
    </fcs_function>
    <fcs_function name="fcs/aileron/rate-free-rad_s">
      <description>Phi21 (p - cmd) + Phi22 v, Phi21 = -wn^2 e s/wd, Phi22 = e (c - sigma s/wd)</description>
      <function>
        <sum>
          <product>
            <value>-1.0</value>
            <property>fcs/aileron/natural-frequency-rad_s</property> <property>fcs/aileron/natural-frequency-rad_s</property>
            <property>fcs/aileron/step-decay</property> <property>fcs/aileron/step-sin-over-wd-s</property>
            <difference> <property>fcs/aileron/position-rad</property> <property>fcs/aileron/cmd-rad</property> </difference>
          </product>
          <product>
            <property>fcs/aileron/step-decay</property>
            <difference> <property>fcs/aileron/step-cos</property> <product> <property>fcs/aileron/decay-rate-1_s</property> <property>fcs/aileron/step-sin-over-wd-s</property> </product> </difference>
            <property>fcs/aileron/rate-rad_s</property>
          </product>
        </sum>
      </function>
    </fcs_function>

    <!-- saturation: rate limit, then the position stops -->
    <fcs_function name="fcs/aileron/rate-limited-rad_s">
      <function>
        <min> <property>fcs/aileron/rate-max-rad_s</property> <max> <property>fcs/aileron/rate-min-rad_s</property> <property>fcs/aileron/rate-free-rad_s</property> </max> </min>
      </function>
    </fcs_function>
    <fcs_function name="fcs/aileron/position-predicted-rad">
      <function>
        <ifthen>
          <or>
            <gt> <property>fcs/aileron/rate-free-rad_s</property> <property>fcs/aileron/rate-max-rad_s</property> </gt>
            <lt> <property>fcs/aileron/rate-free-rad_s</property> <property>fcs/aileron/rate-min-rad_s</property> </lt>
          </or>
          <sum>
            <property>fcs/aileron/position-rad</property>
            <product>
              <value>0.5</value> <property>simulation/channel-dt</property>
              <sum> <property>fcs/aileron/rate-rad_s</property> <property>fcs/aileron/rate-limited-rad_s</property> </sum>
            </product>
          </sum>
          <property>fcs/aileron/position-free-rad</property>
        </ifthen>
      </function>
    </fcs_function>
    <fcs_function name="fcs/aileron/at-lower-stop">
      <function>
        <and>
          <le> <property>fcs/aileron/position-predicted-rad</property> <property>fcs/aileron/position-min-rad</property> </le>
          <le> <property>fcs/aileron/rate-limited-rad_s</property> <value>0.0</value> </le>
        </and>
      </function>
    </fcs_function>
    <fcs_function name="fcs/aileron/at-upper-stop">
      <function>
        <and>
          <ge> <property>fcs/aileron/position-predicted-rad</property> <property>fcs/aileron/position-max-rad</property> </ge>
          <ge> <property>fcs/aileron/rate-limited-rad_s</property> <value>0.0</value> </ge>
        </and>
      </function>
    </fcs_function>

    <!-- state update; read above as the previous frame's value -->
    <fcs_function name="fcs/aileron/rate-rad_s">
      <function>
        <ifthen>
          <or> <property>fcs/aileron/at-lower-stop</property> <property>fcs/aileron/at-upper-stop</property> </or>
          <value>0.0</value>
          <property>fcs/aileron/rate-limited-rad_s</property>
        </ifthen>
      </function>
    </fcs_function>
    <fcs_function name="fcs/aileron/position-rad">
      <function>
        <ifthen>
          <property>fcs/aileron/at-lower-stop</property>
          <property>fcs/aileron/position-min-rad</property>
          <ifthen>
            <property>fcs/aileron/at-upper-stop</property>
            <property>fcs/aileron/position-max-rad</property>
            <min> <property>fcs/aileron/position-max-rad</property> <max> <property>fcs/aileron/position-min-rad</property> <property>fcs/aileron/position-predicted-rad</property> </max> </min>
          </ifthen>
        </ifthen>
      </function>
    </fcs_function>
  </channel>


  <property value="40.0">fcs/rudder/natural-frequency-rad_s</property>
  <property value="0.707">fcs/rudder/damping-ratio</property>
  <property value="-0.4363323129985824">fcs/rudder/position-min-rad</property>
  <property value="0.4363323129985824">fcs/rudder/position-max-rad</property>
  <property value="-0.6981317007977318">fcs/rudder/rate-min-rad_s</property>
  <property value="0.6981317007977318">fcs/rudder/rate-max-rad_s</property>

  <channel name="rudder-actuator">
    <summer name="fcs/rudder/cmd-rad">
      <input>fcs/lateral-loop/rudder-cmd-rad</input>
    </summer>
    <fcs_function name="fcs/rudder/rate-dot-rad_s2">
      <function>
        <difference>
          <product>
            <property>fcs/rudder/natural-frequency-rad_s</property> <property>fcs/rudder/natural-frequency-rad_s</property>
            <difference> <property>fcs/rudder/cmd-rad</property> <property>fcs/rudder/position-rad</property> </difference>
          </product>
          <product>
            <value>2.0</value>
            <property>fcs/rudder/damping-ratio</property> <property>fcs/rudder/natural-frequency-rad_s</property>
            <property>fcs/rudder/rate-rad_s</property>
          </product>
        </difference>
      </function>
    </fcs_function>
    <fcs_function name="fcs/rudder/position-dot-rad_s">
      <function> <property>fcs/rudder/rate-rad_s</property> </function>
    </fcs_function>

    <!-- exact zero-order-hold transition of the linear servo over dt -->
    <fcs_function name="fcs/rudder/decay-rate-1_s">
      <function> <product> <property>fcs/rudder/damping-ratio</property> <property>fcs/rudder/natural-frequency-rad_s</property> </product> </function>
    </fcs_function>
    <fcs_function name="fcs/rudder/damped-frequency-rad_s">
      <function>
        <product>
          <property>fcs/rudder/natural-frequency-rad_s</property>
          <pow>
            <difference> <value>1.0</value> <product> <property>fcs/rudder/damping-ratio</property> <property>fcs/rudder/damping-ratio</property> </product> </difference>
            <value>0.5</value>
          </pow>
        </product>
      </function>
    </fcs_function>
    <fcs_function name="fcs/rudder/step-decay">
      <function>
        <exp> <product> <value>-1.0</value> <property>fcs/rudder/decay-rate-1_s</property> <property>simulation/channel-dt</property> </product> </exp>
      </function>
    </fcs_function>
    <fcs_function name="fcs/rudder/step-cos">
      <function> <cos> <product> <property>fcs/rudder/damped-frequency-rad_s</property> <property>simulation/channel-dt</property> </product> </cos> </function>
    </fcs_function>
    <fcs_function name="fcs/rudder/step-sin-over-wd-s">
      <function>
        <quotient>
          <sin> <product> <property>fcs/rudder/damped-frequency-rad_s</property> <property>simulation/channel-dt</property> </product> </sin>
          <property>fcs/rudder/damped-frequency-rad_s</property>
        </quotient>
      </function>
    </fcs_function>
    <fcs_function name="fcs/rudder/position-free-rad">
      <description>p + (1 - Phi11) (cmd - p) + Phi12 v, Phi11 = e (c + sigma s/wd), Phi12 = e s/wd</description>
      <function>
        <sum>
          <property>fcs/rudder/position-rad</property>
          <product>
            <difference>
              <value>1.0</value>
              <product>
                <property>fcs/rudder/step-decay</property>
                <sum> <property>fcs/rudder/step-cos</property> <product> <property>fcs/rudder/decay-rate-1_s</property> <property>fcs/rudder/step-sin-over-wd-s</property> </product> </sum>
              </product>
            </difference>
            <difference> <property>fcs/rudder/cmd-rad</property> <property>fcs/rudder/position-rad</property> </difference>
          </product>
          <product> <property>fcs/rudder/step-decay</property> <property>fcs/rudder/step-sin-over-wd-s</property> <property>fcs/rudder/rate-rad_s</property> </product>
        </sum>
      </function>
    </fcs_function>
    <fcs_function name="fcs/rudder/rate-free-rad_s">
      <description>Phi21 (p - cmd) + Phi22 v, Phi21 = -wn^2 e s/wd, Phi22 = e (c - sigma s/wd)</description>
      <function>
        <sum>
          <product>
            <value>-1.0</value>
            <property>fcs/rudder/natural-frequency-rad_s</property> <property>fcs/rudder/natural-frequency-rad_s</property>
            <property>fcs/rudder/step-decay</property> <property>fcs/rudder/step-sin-over-wd-s</property>
            <difference> <property>fcs/rudder/position-rad</property> <property>fcs/rudder/cmd-rad</property> </difference>
          </product>
          <product>
            <property>fcs/rudder/step-decay</property>
            <difference> <property>fcs/rudder/step-cos</property> <product> <property>fcs/rudder/decay-rate-1_s</property> <property>fcs/rudder/step-sin-over-wd-s</property> </product> </difference>
            <property>fcs/rudder/rate-rad_s</property>
          </product>
        </sum>
      </function>
    </fcs_function>

    <!-- saturation: rate limit, then the position stops -->
    <fcs_function name="fcs/rudder/rate-limited-rad_s">
      <function>
        <min> <property>fcs/rudder/rate-max-rad_s</property> <max> <property>fcs/rudder/rate-min-rad_s</property> <property>fcs/rudder/rate-free-rad_s</property> </max> </min>
      </function>
    </fcs_function>
    <fcs_function name="fcs/rudder/position-predicted-rad">
      <function>
        <ifthen>
          <or>
            <gt> <property>fcs/rudder/rate-free-rad_s</property> <property>fcs/rudder/rate-max-rad_s</property> </gt>
            <lt> <property>fcs/rudder/rate-free-rad_s</property> <property>fcs/rudder/rate-min-rad_s</property> </lt>
          </or>
          <sum>
            <property>fcs/rudder/position-rad</property>
            <product>
              <value>0.5</value> <property>simulation/channel-dt</property>
              <sum> <property>fcs/rudder/rate-rad_s</property> <property>fcs/rudder/rate-limited-rad_s</property> </sum>
            </product>
          </sum>
          <property>fcs/rudder/position-free-rad</property>
        </ifthen>
      </function>
    </fcs_function>
    <fcs_function name="fcs/rudder/at-lower-stop">
      <function>
        <and>
          <le> <property>fcs/rudder/position-predicted-rad</property> <property>fcs/rudder/position-min-rad</property> </le>
          <le> <property>fcs/rudder/rate-limited-rad_s</property> <value>0.0</value> </le>
        </and>
      </function>
    </fcs_function>
    <fcs_function name="fcs/rudder/at-upper-stop">
      <function>
        <and>
          <ge> <property>fcs/rudder/position-predicted-rad</property> <property>fcs/rudder/position-max-rad</property> </ge>
          <ge> <property>fcs/rudder/rate-limited-rad_s</property> <value>0.0</value> </ge>
        </and>
      </function>
    </fcs_function>

    <!-- state update; read above as the previous frame's value -->
    <fcs_function name="fcs/rudder/rate-rad_s">
      <function>
        <ifthen>
          <or> <property>fcs/rudder/at-lower-stop</property> <property>fcs/rudder/at-upper-stop</property> </or>
          <value>0.0</value>
          <property>fcs/rudder/rate-limited-rad_s</property>
        </ifthen>
      </function>
    </fcs_function>
    <fcs_function name="fcs/rudder/position-rad">
      <function>
        <ifthen>
          <property>fcs/rudder/at-lower-stop</property>
          <property>fcs/rudder/position-min-rad</property>
          <ifthen>
            <property>fcs/rudder/at-upper-stop</property>
            <property>fcs/rudder/position-max-rad</property>
            <min> <property>fcs/rudder/position-max-rad</property> <max> <property>fcs/rudder/position-min-rad</property> <property>fcs/rudder/position-predicted-rad</property> </max> </min>
          </ifthen>
        </ifthen>
      </function>
    </fcs_function>
  </channel>

  <property value="40.0">fcs/elevator/natural-frequency-rad_s</property>
  <property value="0.707">fcs/elevator/damping-ratio</property>
  <property value="-0.4363323129985824">fcs/elevator/position-min-rad</property>
  <property value="0.4363323129985824">fcs/elevator/position-max-rad</property>
  <property value="-0.6981317007977318">fcs/elevator/rate-min-rad_s</property>
  <property value="0.6981317007977318">fcs/elevator/rate-max-rad_s</property>

  <channel name="elevator-actuator">
    <summer name="fcs/elevator/cmd-rad">
      <input>fcs/normal-loop/elevator-cmd-rad</input>
    </summer>
    <fcs_function name="fcs/elevator/rate-dot-rad_s2">
      <function>
        <difference>
          <product>
            <property>fcs/elevator/natural-frequency-rad_s</property> <property>fcs/elevator/natural-frequency-rad_s</property>
            <difference> <property>fcs/elevator/cmd-rad</property> <property>fcs/elevator/position-rad</property> </difference>
          </product>
          <product>
            <value>2.0</value>
            <property>fcs/elevator/damping-ratio</property> <property>fcs/elevator/natural-frequency-rad_s</property>
            <property>fcs/elevator/rate-rad_s</property>
          </product>
        </difference>
      </function>
    </fcs_function>
    <fcs_function name="fcs/elevator/position-dot-rad_s">
      <function> <property>fcs/elevator/rate-rad_s</property> </function>
    </fcs_function>

    <!-- exact zero-order-hold transition of the linear servo over dt -->
    <fcs_function name="fcs/elevator/decay-rate-1_s">
      <function> <product> <property>fcs/elevator/damping-ratio</property> <property>fcs/elevator/natural-frequency-rad_s</property> </product> </function>
    </fcs_function>
    <fcs_function name="fcs/elevator/damped-frequency-rad_s">
      <function>
        <product>
          <property>fcs/elevator/natural-frequency-rad_s</property>
          <pow>
            <difference> <value>1.0</value> <product> <property>fcs/elevator/damping-ratio</property> <property>fcs/elevator/damping-ratio</property> </product> </difference>
            <value>0.5</value>
          </pow>
        </product>
      </function>
    </fcs_function>
    <fcs_function name="fcs/elevator/step-decay">
      <function>
        <exp> <product> <value>-1.0</value> <property>fcs/elevator/decay-rate-1_s</property> <property>simulation/channel-dt</property> </product> </exp>
      </function>
    </fcs_function>
    <fcs_function name="fcs/elevator/step-cos">
      <function> <cos> <product> <property>fcs/elevator/damped-frequency-rad_s</property> <property>simulation/channel-dt</property> </product> </cos> </function>
    </fcs_function>
    <fcs_function name="fcs/elevator/step-sin-over-wd-s">
      <function>
        <quotient>
          <sin> <product> <property>fcs/elevator/damped-frequency-rad_s</property> <property>simulation/channel-dt</property> </product> </sin>
          <property>fcs/elevator/damped-frequency-rad_s</property>
        </quotient>
      </function>
    </fcs_function>
    <fcs_function name="fcs/elevator/position-free-rad">
      <description>p + (1 - Phi11) (cmd - p) + Phi12 v, Phi11 = e (c + sigma s/wd), Phi12 = e s/wd</description>
      <function>
        <sum>
          <property>fcs/elevator/position-rad</property>
          <product>
            <difference>
              <value>1.0</value>
              <product>
                <property>fcs/elevator/step-decay</property>
                <sum> <property>fcs/elevator/step-cos</property> <product> <property>fcs/elevator/decay-rate-1_s</property> <property>fcs/elevator/step-sin-over-wd-s</property> </product> </sum>
              </product>
            </difference>
            <difference> <property>fcs/elevator/cmd-rad</property> <property>fcs/elevator/position-rad</property> </difference>
          </product>
          <product> <property>fcs/elevator/step-decay</property> <property>fcs/elevator/step-sin-over-wd-s</property> <property>fcs/elevator/rate-rad_s</property> </product>
        </sum>
      </function>
    </fcs_function>
    <fcs_function name="fcs/elevator/rate-free-rad_s">
      <description>Phi21 (p - cmd) + Phi22 v, Phi21 = -wn^2 e s/wd, Phi22 = e (c - sigma s/wd)</description>
      <function>
        <sum>
          <product>
            <value>-1.0</value>
            <property>fcs/elevator/natural-frequency-rad_s</property> <property>fcs/elevator/natural-frequency-rad_s</property>
            <property>fcs/elevator/step-decay</property> <property>fcs/elevator/step-sin-over-wd-s</property>
            <difference> <property>fcs/elevator/position-rad</property> <property>fcs/elevator/cmd-rad</property> </difference>
          </product>
          <product>
            <property>fcs/elevator/step-decay</property>
            <difference> <property>fcs/elevator/step-cos</property> <product> <property>fcs/elevator/decay-rate-1_s</property> <property>fcs/elevator/step-sin-over-wd-s</property> </product> </difference>
            <property>fcs/elevator/rate-rad_s</property>
          </product>
        </sum>
      </function>
    </fcs_function>

    <!-- saturation: rate limit, then the position stops -->
    <fcs_function name="fcs/elevator/rate-limited-rad_s">
      <function>
        <min> <property>fcs/elevator/rate-max-rad_s</property> <max> <property>fcs/elevator/rate-min-rad_s</property> <property>fcs/elevator/rate-free-rad_s</property> </max> </min>
      </function>
    </fcs_function>
    <fcs_function name="fcs/elevator/position-predicted-rad">
      <function>
        <ifthen>
          <or>
            <gt> <property>fcs/elevator/rate-free-rad_s</property> <property>fcs/elevator/rate-max-rad_s</property> </gt>
            <lt> <property>fcs/elevator/rate-free-rad_s</property> <property>fcs/elevator/rate-min-rad_s</property> </lt>
          </or>
          <sum>
            <property>fcs/elevator/position-rad</property>
            <product>
              <value>0.5</value> <property>simulation/channel-dt</property>
              <sum> <property>fcs/elevator/rate-rad_s</property> <property>fcs/elevator/rate-limited-rad_s</property> </sum>
            </product>
          </sum>
          <property>fcs/elevator/position-free-rad</property>
        </ifthen>
      </function>
    </fcs_function>
    <fcs_function name="fcs/elevator/at-lower-stop">
      <function>
        <and>
          <le> <property>fcs/elevator/position-predicted-rad</property> <property>fcs/elevator/position-min-rad</property> </le>
          <le> <property>fcs/elevator/rate-limited-rad_s</property> <value>0.0</value> </le>
        </and>
      </function>
    </fcs_function>
    <fcs_function name="fcs/elevator/at-upper-stop">
      <function>
        <and>
          <ge> <property>fcs/elevator/position-predicted-rad</property> <property>fcs/elevator/position-max-rad</property> </ge>
          <ge> <property>fcs/elevator/rate-limited-rad_s</property> <value>0.0</value> </ge>
        </and>
      </function>
    </fcs_function>

    <!-- state update; read above as the previous frame's value -->
    <fcs_function name="fcs/elevator/rate-rad_s">
      <function>
        <ifthen>
          <or> <property>fcs/elevator/at-lower-stop</property> <property>fcs/elevator/at-upper-stop</property> </or>
          <value>0.0</value>
          <property>fcs/elevator/rate-limited-rad_s</property>
        </ifthen>
      </function>
    </fcs_function>
    <fcs_function name="fcs/elevator/position-rad">
      <function>
        <ifthen>
          <property>fcs/elevator/at-lower-stop</property>
          <property>fcs/elevator/position-min-rad</property>
          <ifthen>
            <property>fcs/elevator/at-upper-stop</property>
            <property>fcs/elevator/position-max-rad</property>
            <min> <property>fcs/elevator/position-max-rad</property> <max> <property>fcs/elevator/position-min-rad</property> <property>fcs/elevator/position-predicted-rad</property> </max> </min>
          </ifthen>
        </ifthen>
      </function>
    </fcs_function>
  </channel>
</system>
