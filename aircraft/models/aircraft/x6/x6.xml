<?xml version="1.0"?>
<!--
  Aurelia X6-class ownship hexarotor for the ViSafe encounter simulator (written for this project).
  Hexa-X, 1.2 m motor-to-motor wheelbase, 22 in propellers, 10 kg take-off mass.
  Drag fitted to ArduCopter SITL (hexa, default parameters): at ANGLE_MAX = 30 deg the level
  speed tops out near 10.15 m/s (reference: pitch 29.6 deg at 10.03 m/s, 30.0 deg at 10.14 m/s).
  Rotors: systems/x6_rotors.xml (generated from aircraft/multirotor.py) runs the body-rate
  loops, the hexa mixer and six rotors (motor command -> first-order spin-up lag -> thrust
  k_T w^2, drag torque k_Q w^2) in the FCS at every step; their resultant about the CG is
  applied here through external_reactions, driven by four FCS outputs (the moments are the
  exact sum over the rotor hubs, the same thing as six forces at the hubs plus the drag
  torques):
    external_reactions/rotor-thrust/magnitude        lbf, along body -z (up), at the CG
    external_reactions/rotor-roll/magnitude-lbsft    body x moment
    external_reactions/rotor-pitch/magnitude-lbsft   body y moment
    external_reactions/rotor-yaw/magnitude-lbsft     body z moment (rotor drag torques)
  Body drag: isotropic, D = qbar * CdA + c_lin * V (aero/cd-area-sqft, aero/drag-linear-lbf_fps,
  read by the Python trim too). Small linear rotational damping. No contact points: encounters are flown
  airborne.
-->
<fdm_config name="x6" version="2.0" release="BETA">
  <fileheader>
    <author>ViSafe encounter simulator</author>
    <description>Aurelia X6-class ownship hexarotor</description>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 1.0 </wingarea>
    <wingspan unit="M"> 1.0 </wingspan>
    <chord unit="M"> 1.0 </chord>
    <location name="AERORP" unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
    <location name="VRP" unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
  </metrics>

  <mass_balance>
    <ixx unit="KG*M2"> 0.42 </ixx>
    <iyy unit="KG*M2"> 0.42 </iyy>
    <izz unit="KG*M2"> 0.8 </izz>
    <emptywt unit="KG"> 10.0 </emptywt>
    <location name="CG" unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
  </mass_balance>

  <ground_reactions/>

  <external_reactions>
    <force name="rotor-thrust" frame="BODY">
      <location unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
      <direction> <x> 0.0 </x> <y> 0.0 </y> <z> -1.0 </z> </direction>
    </force>
    <moment name="rotor-roll" frame="BODY">
      <direction> <x> 1.0 </x> <y> 0.0 </y> <z> 0.0 </z> </direction>
    </moment>
    <moment name="rotor-pitch" frame="BODY">
      <direction> <x> 0.0 </x> <y> 1.0 </y> <z> 0.0 </z> </direction>
    </moment>
    <moment name="rotor-yaw" frame="BODY">
      <direction> <x> 0.0 </x> <y> 0.0 </y> <z> 1.0 </z> </direction>
    </moment>
  </external_reactions>

  <system file="x6_rotors"/>

  <system name="x6_params">
    <property value="4.9708"> aero/cd-area-sqft </property>
    <property value="0.19255"> aero/drag-linear-lbf_fps </property>
  </system>

  <aerodynamics>
    <axis name="DRAG">
      <function name="aero/force/drag_body">
        <description>Isotropic body drag: quadratic CdA = 0.4618 m^2 plus linear (rotor H-force) 2.810 N s/m</description>
        <sum>
          <product>
            <property>aero/qbar-psf</property>
            <property>aero/cd-area-sqft</property>
          </product>
          <product>
            <property>velocities/vt-fps</property>
            <property>aero/drag-linear-lbf_fps</property>
          </product>
        </sum>
      </function>
    </axis>
    <axis name="ROLL">
      <function name="aero/moment/roll_damping">
        <description>Rotational damping, 0.05 N m s/rad (0.0369 lbf ft s)</description>
        <product> <property>velocities/p-aero-rad_sec</property> <value> -0.0369 </value> </product>
      </function>
    </axis>
    <axis name="PITCH">
      <function name="aero/moment/pitch_damping">
        <description>Rotational damping, 0.05 N m s/rad</description>
        <product> <property>velocities/q-aero-rad_sec</property> <value> -0.0369 </value> </product>
      </function>
    </axis>
    <axis name="YAW">
      <function name="aero/moment/yaw_damping">
        <description>Rotational damping, 0.05 N m s/rad</description>
        <product> <property>velocities/r-aero-rad_sec</property> <value> -0.0369 </value> </product>
      </function>
    </axis>
  </aerodynamics>
</fdm_config>
