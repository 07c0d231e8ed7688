<?xml version="1.0"?>
<!--
  ViSafe VTOL quadplane intruder, written for this project (no file of another model copied).

  A 20 kg, 3.18 m span quadplane of the class of the JOUAV CW-15 / Foxtech Great Shark:
  high-aspect wing with two booms carrying four 22 in lift rotors (Quad X), a 20 x 12 in pusher
  on the fuselage's tail, servo-driven aileron, elevator and rudder.

  Geometry (body FRD about the CG; structural frame x aft, y right, z up, CG at x = 0.90 m):
    span b = 3.18 m, overall length 2.10 m, overall height 0.506 m (landing skids to the top of
    the fin), so the frontal silhouette (span x height) has the diagonal
    sqrt(3.18^2 + 0.506^2) = 3.220 m, the figure the reaction-time profile uses (l = 3.22 m).
    Wing area S = 1.26 m^2, chord c = 0.396 m, aspect ratio 8.0. Lift rotor hubs at
    (+-0.55, +-0.65, -0.10) m, radius 0.28 m. Pusher at (-0.80, 0, 0) m, on the CG's height.

  Aerodynamics (per rad; about the CG = aerodynamic reference point), chosen from textbook
  values for a small UAV of this layout:
    CL = CL(alpha) table (CL0 = 0.30, CL_alpha = 5.0 in the linear range, stall near 12 deg,
         CL_max 1.32) + CL_de de;  CD = 0.040 + CL^2 / (pi e AR) (e = 0.8) + high-alpha drag;
    CY_beta -0.35, CY_dr 0.12; Cl_beta -0.06, Cl_p -0.45, Cl_r 0.12, Cl_da 0.25;
    Cm0 0.02, Cm_alpha -0.8, Cm_q -12, Cm_de -1.0; Cn_beta 0.07, Cn_r -0.12, Cn_p -0.03,
    Cn_dr -0.06.
  Level trim at 1.185 kg/m^3 (Nardo, 340 m): 18 m/s alpha 6.0 deg, elevator -3.7 deg, drag
  17.5 N, pusher 4150 rpm; 30 m/s alpha -0.2 deg, elevator 1.3 deg, drag 29.7 N, pusher
  6000 rpm (75 % command); 35 m/s alpha -1.1 deg at 86 % command. Stall about 14 m/s.
  The four lift rotors and the pusher are modelled at motor level in systems/vtol_rotors.xml
  (thrust and drag torque from the motor command, first-order spin-up lag), the inner loops in
  systems/vtol_autopilot.xml. There are no ground contacts: the intruder is flown airborne.
-->
<fdm_config name="ViSafe VTOL quadplane" version="2.0" release="ALPHA">

  <fileheader>
    <author>ViSafe encounter simulator project</author>
    <filecreationdate>2026-12-13</filecreationdate>
    <version>1.0</version>
    <description>VTOL quadplane intruder (20 kg, 3.18 m span) for mid-air encounter simulation.</description>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 1.26 </wingarea>
    <wingspan unit="M"> 3.18 </wingspan>
    <chord unit="M"> 0.396 </chord>
    <htailarea unit="M2"> 0.20 </htailarea>
    <htailarm unit="M"> 1.00 </htailarm>
    <vtailarea unit="M2"> 0.12 </vtailarea>
    <vtailarm unit="M"> 1.00 </vtailarm>
    <location name="AERORP" unit="M"><x> 0.90 </x><y> 0.0 </y><z> 0.0 </z></location>
    <location name="EYEPOINT" unit="M"><x> 0.30 </x><y> 0.0 </y><z> 0.0 </z></location>
    <location name="VRP" unit="M"><x> 0.90 </x><y> 0.0 </y><z> 0.0 </z></location>
  </metrics>

  <mass_balance>
    <ixx unit="KG*M2"> 4.0 </ixx>
    <iyy unit="KG*M2"> 3.0 </iyy>
    <izz unit="KG*M2"> 6.5 </izz>
    <ixz unit="KG*M2"> 0.0 </ixz>
    <emptywt unit="KG"> 20.0 </emptywt>
    <location name="CG" unit="M"><x> 0.90 </x><y> 0.0 </y><z> 0.0 </z></location>
  </mass_balance>

  <ground_reactions>
  </ground_reactions>

  <propulsion>
  </propulsion>

  <system file="vtol_rotors"/>
  <system file="vtol_autopilot"/>

  <flight_control name="vtol_quadplane">
  </flight_control>

  <external_reactions>
    <force name="rotor1" frame="BODY">
      <function><property>fcs/rotor1/thrust-lbs</property></function>
      <!-- body FRD hub (+0.55, +0.65, -0.10) m from the CG -->
      <location unit="M"><x>0.35</x><y>0.65</y><z>0.10</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <moment name="rotor1-torque" frame="BODY">
      <function><property>fcs/rotor1/yaw-moment-lbsft</property></function>
      <direction><x>0</x><y>0</y><z>1</z></direction>
    </moment>
    <force name="rotor2" frame="BODY">
      <function><property>fcs/rotor2/thrust-lbs</property></function>
      <!-- body FRD hub (-0.55, -0.65, -0.10) m from the CG -->
      <location unit="M"><x>1.45</x><y>-0.65</y><z>0.10</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <moment name="rotor2-torque" frame="BODY">
      <function><property>fcs/rotor2/yaw-moment-lbsft</property></function>
      <direction><x>0</x><y>0</y><z>1</z></direction>
    </moment>
    <force name="rotor3" frame="BODY">
      <function><property>fcs/rotor3/thrust-lbs</property></function>
      <!-- body FRD hub (+0.55, -0.65, -0.10) m from the CG -->
      <location unit="M"><x>0.35</x><y>-0.65</y><z>0.10</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <moment name="rotor3-torque" frame="BODY">
      <function><property>fcs/rotor3/yaw-moment-lbsft</property></function>
      <direction><x>0</x><y>0</y><z>1</z></direction>
    </moment>
    <force name="rotor4" frame="BODY">
      <function><property>fcs/rotor4/thrust-lbs</property></function>
      <!-- body FRD hub (-0.55, +0.65, -0.10) m from the CG -->
      <location unit="M"><x>1.45</x><y>0.65</y><z>0.10</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <moment name="rotor4-torque" frame="BODY">
      <function><property>fcs/rotor4/yaw-moment-lbsft</property></function>
      <direction><x>0</x><y>0</y><z>1</z></direction>
    </moment>

    <force name="pusher" frame="BODY">
      <function><property>fcs/pusher/thrust-lbs</property></function>
      <location unit="M"><x>1.70</x><y>0.00</y><z>0.00</z></location>
      <direction><x>1</x><y>0</y><z>0</z></direction>
    </force>
    <moment name="pusher-torque" frame="BODY">
      <function><property>fcs/pusher/roll-moment-lbsft</property></function>
      <direction><x>1</x><y>0</y><z>0</z></direction>
    </moment>
  </external_reactions>

  <aerodynamics>

    <function name="aero/coefficient/CL">
      <description>Lift coefficient of the whole aircraft</description>
      <sum>
        <table>
          <independentVar>aero/alpha-rad</independentVar>
          <tableData>
            -1.571   0.00
            -0.600  -0.80
            -0.300  -0.75
            -0.200  -0.70
             0.000   0.30
             0.180   1.20
             0.220   1.32
             0.260   1.18
             0.350   1.00
             0.600   0.95
             1.000   0.60
             1.571   0.00
          </tableData>
        </table>
        <product><value>0.35</value><property>fcs/surface/elevator-rad</property></product>
      </sum>
    </function>

    <axis name="DRAG">
      <function name="aero/force/drag">
        <description>Parasite + induced + high-alpha drag</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <sum>
            <value>0.040</value>
            <product>
              <value>0.04974</value>
              <property>aero/coefficient/CL</property>
              <property>aero/coefficient/CL</property>
            </product>
            <table>
              <independentVar>aero/alpha-rad</independentVar>
              <tableData>
                -1.571   1.20
                -0.600   0.60
                -0.250   0.00
                 0.250   0.00
                 0.600   0.60
                 1.571   1.20
              </tableData>
            </table>
            <product>
              <value>0.15</value>
              <abs><property>aero/beta-rad</property></abs>
            </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/force/side">
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <sum>
            <product><value>-0.35</value><property>aero/beta-rad</property></product>
            <product><value>0.12</value><property>fcs/surface/rudder-rad</property></product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="LIFT">
      <function name="aero/force/lift">
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/coefficient/CL</property>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/moment/roll">
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <sum>
            <product><value>-0.06</value><property>aero/beta-rad</property></product>
            <product>
              <value>-0.45</value><property>aero/bi2vel</property><property>velocities/p-aero-rad_sec</property>
            </product>
            <product>
              <value>0.12</value><property>aero/bi2vel</property><property>velocities/r-aero-rad_sec</property>
            </product>
            <product><value>0.25</value><property>fcs/surface/aileron-rad</property></product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/moment/pitch">
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/cbarw-ft</property>
          <sum>
            <value>0.02</value>
            <product><value>-0.8</value><property>aero/alpha-rad</property></product>
            <product>
              <value>-12.0</value><property>aero/ci2vel</property><property>velocities/q-aero-rad_sec</property>
            </product>
            <product><value>-1.0</value><property>fcs/surface/elevator-rad</property></product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/moment/yaw">
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <sum>
            <product><value>0.07</value><property>aero/beta-rad</property></product>
            <product>
              <value>-0.12</value><property>aero/bi2vel</property><property>velocities/r-aero-rad_sec</property>
            </product>
            <product>
              <value>-0.03</value><property>aero/bi2vel</property><property>velocities/p-aero-rad_sec</property>
            </product>
            <product><value>-0.06</value><property>fcs/surface/rudder-rad</property></product>
          </sum>
        </product>
      </function>
    </axis>

  </aerodynamics>

</fdm_config>
