<?xml version="1.0"?>
<fdm_config name="twin_turboprop" version="2.0" release="ALPHA">
<!--
  Generic twin-turboprop light transport of DHC-6 class, in flight only
  (its fixed gear is there because JSBSim requires one), written for flightval.

  Sources of the figures (the XML itself is ours):
  - Mass 5.7 t, wing area 39 m2, span 19.8 m, mean chord 1.98 m: DHC-6-300
    class figures (jsbsim's DHC6 model: 422.5 ft2, 65 ft, 6.5 ft, 12500 lb
    maximum weight).
  - Moments of inertia: jsbsim's DHC6 model (Ixx 19317, Iyy 24679,
    Izz 35344, Ixz -1099 slug ft2 at 10114 lb), scaled by the mass ratio
    12600/10114 = 1.246.
  - Engines and thrust: jsbsim's engine library, PT6A-27 turbine model with
    the direct thruster, by reference; engine stations from the DHC6 model.
  - Aerodynamic coefficients: linear derivatives of DHC-6 class. Taken from
    jsbsim's DHC6 model where it gives a single value: CYb -0.6, CYdr 0.15,
    CYp -0.2, CYr 0.4, Clp -0.5, Cldr 0.015, Cmq -34.2, Cmadot -8,
    Cnr -0.18, Cnp -0.06, Cndr -0.125, Clda 0.15 (as a magnitude), K 0.039.
    Ours, chosen in the range of textbook values for straight-winged
    twin turboprops (Roskam, Airplane Flight Dynamics, part I, appendix B):
    CL0 0.25, CLalpha 5.7, CLq 7, CLde 0.4, CD0 0.045, Cm0 0.06,
    Cmalpha -1.3, Cmde -1.5, Clb -0.09, Clr 0.15, Cnb 0.10, Cnda -0.012.

  Sign conventions: each aileron position is counted positive in the sense
  that rolls the aircraft right (right wing down), so a positive symmetric
  aileron deflection gives a positive rolling moment. Rudder positive
  trailing edge left (nose-left yawing moment), elevator positive trailing
  edge down (nose-down pitching moment), as in JSBSim.

  Each aileron carries half of the symmetric aileron's roll and yaw
  coefficients, so equal left and right positions give exactly the moments
  of a symmetric aileron of that deflection.
-->
  <fileheader>
    <author>flightval</author>
    <description>Generic twin-turboprop transport, DHC-6 class</description>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 39.0 </wingarea>
    <wingspan unit="M"> 19.8 </wingspan>
    <chord unit="M"> 1.98 </chord>
    <htailarea unit="FT2"> 98.18 </htailarea>
    <htailarm unit="FT"> 24.75 </htailarm>
    <vtailarea unit="FT2"> 76.05 </vtailarea>
    <vtailarm unit="FT"> 24.0 </vtailarm>
    <location name="AERORP" unit="IN"> <x> 211.8 </x> <y> 0 </y> <z> -14.9 </z> </location>
    <location name="EYEPOINT" unit="IN"> <x> 93.6 </x> <y> -18.2 </y> <z> 31.2 </z> </location>
    <location name="VRP" unit="IN"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </metrics>

  <mass_balance negated_crossproduct_inertia="true">
    <ixx unit="SLUG*FT2"> 24070 </ixx>
    <iyy unit="SLUG*FT2"> 30750 </iyy>
    <izz unit="SLUG*FT2"> 44040 </izz>
    <ixz unit="SLUG*FT2"> -1370 </ixz>
    <emptywt unit="LBS"> 11000 </emptywt>
    <location name="CG" unit="IN"> <x> 211.8 </x> <y> 0 </y> <z> -14.9 </z> </location>
    <!-- flightval's Monte Carlo payload (flightval/perturbations.py): zero weight, so the
         aircraft is the one above; a draw sets its weight and location through
         inertia/pointmass-weight-lbs[0] and inertia/pointmass-location-{X,Y,Z}-inches[0] -->
    <pointmass name="payload">
      <weight unit="LBS"> 0 </weight>
      <location unit="IN"> <x> 211.8 </x> <y> 0 </y> <z> -14.9 </z> </location>
    </pointmass>
  </mass_balance>


  <ground_reactions>
    <!-- fixed tricycle gear at the DHC6 model's stations; never touched in flight -->
    <contact type="BOGEY" name="NOSE_LG">
      <location unit="IN"> <x> 75.5 </x> <y> 0 </y> <z> -118.2 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.02 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 3000 </spring_coeff> <damping_coeff unit="LBS/FT/SEC"> 1000 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer> <brake_group> NONE </brake_group> <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="LEFT_MLG">
      <location unit="IN"> <x> 245.9 </x> <y> -77.3 </y> <z> -117.5 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.02 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 10000 </spring_coeff> <damping_coeff unit="LBS/FT/SEC"> 2000 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer> <brake_group> LEFT </brake_group> <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="RIGHT_MLG">
      <location unit="IN"> <x> 245.9 </x> <y> 77.3 </y> <z> -117.5 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.02 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 10000 </spring_coeff> <damping_coeff unit="LBS/FT/SEC"> 2000 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer> <brake_group> RIGHT </brake_group> <retractable> 0 </retractable>
    </contact>
  </ground_reactions>

  <propulsion>
    <engine file="PT6A-27">
      <feed>0</feed>
      <thruster file="direct">
        <location unit="IN"> <x> 142.4 </x> <y> -109.3 </y> <z> -14.9 </z> </location>
        <orient unit="DEG"> <roll> 0 </roll> <pitch> 0 </pitch> <yaw> 0 </yaw> </orient>
      </thruster>
    </engine>
    <engine file="PT6A-27">
      <feed>1</feed>
      <thruster file="direct">
        <location unit="IN"> <x> 142.4 </x> <y> 109.3 </y> <z> -14.9 </z> </location>
        <orient unit="DEG"> <roll> 0 </roll> <pitch> 0 </pitch> <yaw> 0 </yaw> </orient>
      </thruster>
    </engine>
    <tank type="FUEL">
      <location unit="IN"> <x> 211.8 </x> <y> -60 </y> <z> -14.9 </z> </location>
      <capacity unit="LBS"> 1290 </capacity>
      <contents unit="LBS"> 800 </contents>
    </tank>
    <tank type="FUEL">
      <location unit="IN"> <x> 211.8 </x> <y> 60 </y> <z> -14.9 </z> </location>
      <capacity unit="LBS"> 1290 </capacity>
      <contents unit="LBS"> 800 </contents>
    </tank>
  </propulsion>

  <system file="inner-loops"/>
  <system file="actuators"/>

  <aerodynamics>
    <axis name="DRAG">
      <function name="aero/force/drag-basic">
        <description>Drag at zero lift</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <value>0.045</value>
        </product>
      </function>
      <function name="aero/force/drag-induced">
        <description>Induced drag, K * CL^2</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <property>aero/cl-squared</property>
          <value>0.039</value>
        </product>
      </function>
      <function name="aero/force/drag-sideslip">
        <description>Drag due to sideslip</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <table>
            <independentVar>aero/mag-beta-rad</independentVar>
            <tableData>
              0.00  0.000
              0.26  0.050
              1.57  1.230
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/drag-elevator">
        <description>Drag due to elevator deflection</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <abs><property>fcs/elevator/position-rad</property></abs>
          <value>0.035</value>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/force/side-beta">
        <description>Side force due to sideslip</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <property>aero/beta-rad</property>
          <value>-0.6</value>
        </product>
      </function>
      <function name="aero/force/side-roll-rate">
        <description>Side force due to roll rate</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <property>aero/bi2vel</property> <property>velocities/p-aero-rad_sec</property>
          <value>-0.2</value>
        </product>
      </function>
      <function name="aero/force/side-yaw-rate">
        <description>Side force due to yaw rate</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <property>aero/bi2vel</property> <property>velocities/r-aero-rad_sec</property>
          <value>0.4</value>
        </product>
      </function>
      <function name="aero/force/side-rudder">
        <description>Side force due to rudder</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <property>fcs/rudder/position-rad</property>
          <value>0.15</value>
        </product>
      </function>
    </axis>

    <axis name="LIFT">
      <function name="aero/force/lift-alpha">
        <description>Lift due to alpha: CL0 + CLalpha * alpha, stalling above 14 deg</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <table>
            <independentVar>aero/alpha-rad</independentVar>
            <tableData>
              -0.3500  -0.6000
              -0.2000  -0.8900
               0.0000   0.2500
               0.2443   1.6425
               0.3000   1.4000
               0.5000   1.0000
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/lift-pitch-rate">
        <description>Lift due to pitch rate</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <property>aero/ci2vel</property> <property>velocities/q-aero-rad_sec</property>
          <value>7.0</value>
        </product>
      </function>
      <function name="aero/force/lift-elevator">
        <description>Lift due to elevator</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <property>fcs/elevator/position-rad</property>
          <value>0.4</value>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/moment/roll-beta">
        <description>Rolling moment due to sideslip (dihedral effect)</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <property>aero/beta-rad</property>
          <value>-0.09</value>
        </product>
      </function>
      <function name="aero/moment/roll-roll-rate">
        <description>Roll damping</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property> <property>velocities/p-aero-rad_sec</property>
          <value>-0.5</value>
        </product>
      </function>
      <function name="aero/moment/roll-yaw-rate">
        <description>Rolling moment due to yaw rate</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property> <property>velocities/r-aero-rad_sec</property>
          <value>0.15</value>
        </product>
      </function>
      <function name="aero/moment/roll-aileron-left">
        <description>Rolling moment of the left aileron: half of Clda = 0.15</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <property>fcs/aileron-left/position-rad</property>
          <value>0.075</value>
        </product>
      </function>
      <function name="aero/moment/roll-aileron-right">
        <description>Rolling moment of the right aileron: half of Clda = 0.15</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <property>fcs/aileron-right/position-rad</property>
          <value>0.075</value>
        </product>
      </function>
      <function name="aero/moment/roll-rudder">
        <description>Rolling moment due to rudder</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <property>fcs/rudder/position-rad</property>
          <value>0.015</value>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/moment/pitch-basic">
        <description>Pitching moment at zero alpha</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/cbarw-ft</property>
          <value>0.06</value>
        </product>
      </function>
      <function name="aero/moment/pitch-alpha">
        <description>Pitching moment due to alpha</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/cbarw-ft</property>
          <property>aero/alpha-rad</property>
          <value>-1.3</value>
        </product>
      </function>
      <function name="aero/moment/pitch-pitch-rate">
        <description>Pitch damping</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/cbarw-ft</property>
          <property>aero/ci2vel</property> <property>velocities/q-aero-rad_sec</property>
          <value>-34.2</value>
        </product>
      </function>
      <function name="aero/moment/pitch-alpha-rate">
        <description>Pitching moment due to alpha rate</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/cbarw-ft</property>
          <property>aero/ci2vel</property> <property>aero/alphadot-rad_sec</property>
          <value>-8.0</value>
        </product>
      </function>
      <function name="aero/moment/pitch-elevator">
        <description>Pitching moment due to elevator</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/cbarw-ft</property>
          <property>fcs/elevator/position-rad</property>
          <value>-1.5</value>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/moment/yaw-beta">
        <description>Yawing moment due to sideslip (weathercock stability)</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <property>aero/beta-rad</property>
          <value>0.10</value>
        </product>
      </function>
      <function name="aero/moment/yaw-yaw-rate">
        <description>Yaw damping</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property> <property>velocities/r-aero-rad_sec</property>
          <value>-0.18</value>
        </product>
      </function>
      <function name="aero/moment/yaw-roll-rate">
        <description>Yawing moment due to roll rate</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property> <property>velocities/p-aero-rad_sec</property>
          <value>-0.06</value>
        </product>
      </function>
      <function name="aero/moment/yaw-rudder">
        <description>Yawing moment due to rudder</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <property>fcs/rudder/position-rad</property>
          <value>-0.125</value>
        </product>
      </function>
      <function name="aero/moment/yaw-aileron-left">
        <description>Adverse yaw of the left aileron: half of Cnda = -0.012</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <property>fcs/aileron-left/position-rad</property>
          <value>-0.006</value>
        </product>
      </function>
      <function name="aero/moment/yaw-aileron-right">
        <description>Adverse yaw of the right aileron: half of Cnda = -0.012</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <property>fcs/aileron-right/position-rad</property>
          <value>-0.006</value>
        </product>
      </function>
    </axis>
  </aerodynamics>
</fdm_config>
