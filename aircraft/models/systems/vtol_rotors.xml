<?xml version="1.0"?>
<!--
  ViSafe VTOL quadplane: the five motors at motor level (written for this project).

  Each motor takes a command fcs/<motor>/cmd-norm in 0..1 (ESC input). The ESC holds a rotor
  speed proportional to the command; the rotor reaches it with a first-order lag (spin-up time
  constant tau, c1 = 1/tau). Thrust and drag torque follow the momentum-free coefficient model
      T = C_T rho n^2 D^4,   Q = C_Q rho n^2 D^5,   n = omega / (2 pi)
  written as T = rho omega^2 kT, Q = rho omega^2 kQ with kT = C_T D^4 / (4 pi^2),
  kQ = C_Q D^5 / (4 pi^2) (SI). The pusher's C_T falls linearly with the advance ratio
  J = V / (n D): C_T = C_T0 (1 - J / J0), so T = rho (kT omega^2 - kV omega V), never negative.

  Lift rotors (ArduPilot Quad X order and spin): 22 in (D = 0.56 m), C_T = 0.10, C_Q = 0.0065,
  omega_max = 575 rad/s (about 97 N each at the site's density), tau = 0.06 s.
  Pusher: 20 x 12 in (D = 0.508 m), C_T0 = 0.10, J0 = 0.95, C_Q = 0.008, omega_max = 840 rad/s
  (about 140 N static, 75 N at 30 m/s), tau = 0.08 s.
  The forces and moments are applied in the aircraft file's external_reactions.
-->
<system name="vtol_rotors">

  <property value="575.0">fcs/vtol/lift-omega-max-rad_sec</property>
  <property value="16.667">fcs/vtol/lift-lag-c1</property>
  <property value="2.4910e-4">fcs/vtol/lift-kt-si</property>
  <property value="9.0670e-6">fcs/vtol/lift-kq-si</property>
  <property value="840.0">fcs/vtol/pusher-omega-max-rad_sec</property>
  <property value="12.5">fcs/vtol/pusher-lag-c1</property>
  <property value="1.6869e-4">fcs/vtol/pusher-kt-si</property>
  <property value="2.1963e-3">fcs/vtol/pusher-kv-si</property>
  <property value="6.8550e-6">fcs/vtol/pusher-kq-si</property>
  <property>fcs/rotor1/cmd-norm</property>
  <property>fcs/rotor2/cmd-norm</property>
  <property>fcs/rotor3/cmd-norm</property>
  <property>fcs/rotor4/cmd-norm</property>
  <property>fcs/pusher/cmd-norm</property>

  <channel name="air density">
    <fcs_function name="fcs/vtol/rho-kg_m3">
      <function>
        <product><property>atmosphere/rho-slugs_ft3</property><value>515.3788</value></product>
      </function>
    </fcs_function>
  </channel>

  <channel name="lift rotor 1">
    <!-- motor command 0..1 -> steady rotor speed (ESC speed control), first-order spin-up lag -->
    <fcs_function name="fcs/rotor1/omega-cmd-rad_sec">
      <function>
        <product>
          <property>fcs/vtol/lift-omega-max-rad_sec</property>
          <max><value>0.0</value><min><value>1.0</value><property>fcs/rotor1/cmd-norm</property></min></max>
        </product>
      </function>
    </fcs_function>
    <lag_filter name="fcs/rotor1/omega-rad_sec">
      <input>fcs/rotor1/omega-cmd-rad_sec</input>
      <c1>fcs/vtol/lift-lag-c1</c1>
    </lag_filter>
    <!-- thrust T = C_T rho n^2 D^4, lbf -->
    <fcs_function name="fcs/rotor1/thrust-lbs">
      <function>
        <product>
          <property>fcs/vtol/rho-kg_m3</property>
          <property>fcs/rotor1/omega-rad_sec</property>
          <property>fcs/rotor1/omega-rad_sec</property>
          <property>fcs/vtol/lift-kt-si</property>
          <value>0.2248089</value>
        </product>
      </function>
    </fcs_function>
    <!-- drag torque on the airframe about body z (FRD), opposite to the rotor's spin, lbf ft -->
    <fcs_function name="fcs/rotor1/yaw-moment-lbsft">
      <function>
        <product>
          <value>1.0</value>
          <property>fcs/vtol/rho-kg_m3</property>
          <property>fcs/rotor1/omega-rad_sec</property>
          <property>fcs/rotor1/omega-rad_sec</property>
          <property>fcs/vtol/lift-kq-si</property>
          <value>0.7375621</value>
        </product>
      </function>
    </fcs_function>
  </channel>

  <channel name="lift rotor 2">
    <!-- motor command 0..1 -> steady rotor speed (ESC speed control), first-order spin-up lag -->
    <fcs_function name="fcs/rotor2/omega-cmd-rad_sec">
      <function>
        <product>
          <property>fcs/vtol/lift-omega-max-rad_sec</property>
          <max><value>0.0</value><min><value>1.0</value><property>fcs/rotor2/cmd-norm</property></min></max>
        </product>
      </function>
    </fcs_function>
    <lag_filter name="fcs/rotor2/omega-rad_sec">
      <input>fcs/rotor2/omega-cmd-rad_sec</input>
      <c1>fcs/vtol/lift-lag-c1</c1>
    </lag_filter>
    <!-- thrust T = C_T rho n^2 D^4, lbf -->
    <fcs_function name="fcs/rotor2/thrust-lbs">
      <function>
        <product>
          <property>fcs/vtol/rho-kg_m3</property>
          <property>fcs/rotor2/omega-rad_sec</property>
          <property>fcs/rotor2/omega-rad_sec</property>
          <property>fcs/vtol/lift-kt-si</property>
          <value>0.2248089</value>
        </product>
      </function>
    </fcs_function>
    <!-- drag torque on the airframe about body z (FRD), opposite to the rotor's spin, lbf ft -->
    <fcs_function name="fcs/rotor2/yaw-moment-lbsft">
      <function>
        <product>
          <value>1.0</value>
          <property>fcs/vtol/rho-kg_m3</property>
          <property>fcs/rotor2/omega-rad_sec</property>
          <property>fcs/rotor2/omega-rad_sec</property>
          <property>fcs/vtol/lift-kq-si</property>
          <value>0.7375621</value>
        </product>
      </function>
    </fcs_function>
  </channel>

  <channel name="lift rotor 3">
    <!-- motor command 0..1 -> steady rotor speed (ESC speed control), first-order spin-up lag -->
    <fcs_function name="fcs/rotor3/omega-cmd-rad_sec">
      <function>
        <product>
          <property>fcs/vtol/lift-omega-max-rad_sec</property>
          <max><value>0.0</value><min><value>1.0</value><property>fcs/rotor3/cmd-norm</property></min></max>
        </product>
      </function>
    </fcs_function>
    <lag_filter name="fcs/rotor3/omega-rad_sec">
      <input>fcs/rotor3/omega-cmd-rad_sec</input>
      <c1>fcs/vtol/lift-lag-c1</c1>
    </lag_filter>
    <!-- thrust T = C_T rho n^2 D^4, lbf -->
    <fcs_function name="fcs/rotor3/thrust-lbs">
      <function>
        <product>
          <property>fcs/vtol/rho-kg_m3</property>
          <property>fcs/rotor3/omega-rad_sec</property>
          <property>fcs/rotor3/omega-rad_sec</property>
          <property>fcs/vtol/lift-kt-si</property>
          <value>0.2248089</value>
        </product>
      </function>
    </fcs_function>
    <!-- drag torque on the airframe about body z (FRD), opposite to the rotor's spin, lbf ft -->
    <fcs_function name="fcs/rotor3/yaw-moment-lbsft">
      <function>
        <product>
          <value>-1.0</value>
          <property>fcs/vtol/rho-kg_m3</property>
          <property>fcs/rotor3/omega-rad_sec</property>
          <property>fcs/rotor3/omega-rad_sec</property>
          <property>fcs/vtol/lift-kq-si</property>
          <value>0.7375621</value>
        </product>
      </function>
    </fcs_function>
  </channel>

  <channel name="lift rotor 4">
    <!-- motor command 0..1 -> steady rotor speed (ESC speed control), first-order spin-up lag -->
    <fcs_function name="fcs/rotor4/omega-cmd-rad_sec">
      <function>
        <product>
          <property>fcs/vtol/lift-omega-max-rad_sec</property>
          <max><value>0.0</value><min><value>1.0</value><property>fcs/rotor4/cmd-norm</property></min></max>
        </product>
      </function>
    </fcs_function>
    <lag_filter name="fcs/rotor4/omega-rad_sec">
      <input>fcs/rotor4/omega-cmd-rad_sec</input>
      <c1>fcs/vtol/lift-lag-c1</c1>
    </lag_filter>
    <!-- thrust T = C_T rho n^2 D^4, lbf -->
    <fcs_function name="fcs/rotor4/thrust-lbs">
      <function>
        <product>
          <property>fcs/vtol/rho-kg_m3</property>
          <property>fcs/rotor4/omega-rad_sec</property>
          <property>fcs/rotor4/omega-rad_sec</property>
          <property>fcs/vtol/lift-kt-si</property>
          <value>0.2248089</value>
        </product>
      </function>
    </fcs_function>
    <!-- drag torque on the airframe about body z (FRD), opposite to the rotor's spin, lbf ft -->
    <fcs_function name="fcs/rotor4/yaw-moment-lbsft">
      <function>
        <product>
          <value>-1.0</value>
          <property>fcs/vtol/rho-kg_m3</property>
          <property>fcs/rotor4/omega-rad_sec</property>
          <property>fcs/rotor4/omega-rad_sec</property>
          <property>fcs/vtol/lift-kq-si</property>
          <value>0.7375621</value>
        </product>
      </function>
    </fcs_function>
  </channel>


  <channel name="pusher">
    <fcs_function name="fcs/pusher/omega-cmd-rad_sec">
      <function>
        <product>
          <property>fcs/vtol/pusher-omega-max-rad_sec</property>
          <max><value>0.0</value><min><value>1.0</value><property>fcs/pusher/cmd-norm</property></min></max>
        </product>
      </function>
    </fcs_function>
    <lag_filter name="fcs/pusher/omega-rad_sec">
      <input>fcs/pusher/omega-cmd-rad_sec</input>
      <c1>fcs/vtol/pusher-lag-c1</c1>
    </lag_filter>
    <!-- T = rho (kT omega^2 - kV omega V), V = axial airspeed (body x), lbf -->
    <fcs_function name="fcs/pusher/thrust-lbs">
      <function>
        <product>
          <value>0.2248089</value>
          <property>fcs/vtol/rho-kg_m3</property>
          <property>fcs/pusher/omega-rad_sec</property>
          <max>
            <value>0.0</value>
            <difference>
              <product>
                <property>fcs/vtol/pusher-kt-si</property>
                <property>fcs/pusher/omega-rad_sec</property>
              </product>
              <product>
                <property>fcs/vtol/pusher-kv-si</property>
                <property>velocities/u-aero-fps</property>
                <value>0.3048</value>
              </product>
            </difference>
          </max>
        </product>
      </function>
    </fcs_function>
    <!-- the pusher spins clockwise seen from behind: reaction roll moment is negative, lbf ft -->
    <fcs_function name="fcs/pusher/roll-moment-lbsft">
      <function>
        <product>
          <value>-0.7375621</value>
          <property>fcs/vtol/rho-kg_m3</property>
          <property>fcs/pusher/omega-rad_sec</property>
          <property>fcs/pusher/omega-rad_sec</property>
          <property>fcs/vtol/pusher-kq-si</property>
        </product>
      </function>
    </fcs_function>
  </channel>

</system>
