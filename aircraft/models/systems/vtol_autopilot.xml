<?xml version="1.0"?>
<!--
  ViSafe VTOL quadplane: fixed-wing inner loops (written for this project), run every JSBSim step.

  Inputs (written by aircraft/vtol.py's guidance at its own, lower rate):
    ap/roll-cmd-rad        bank angle command, rad (positive right wing down)
    ap/pitch-cmd-rad       pitch attitude command, rad (positive nose up)
    ap/elevator-trim-rad   elevator feed-forward from the trim solution, rad
    ap/aileron-trim-rad    aileron feed-forward against the pusher's torque, rad
    ap/fw-integrator-trigger  0 integrate, > 0 hold, < 0 reset the attitude integrators
  Outputs: fcs/surface/aileron-rad, fcs/surface/elevator-rad, fcs/surface/rudder-rad (servo lag 20 ms).

  Surface sign conventions of this model: positive aileron rolls right (Cl_da > 0), positive
  elevator (trailing edge down) pitches nose down (Cm_de < 0), positive rudder (trailing edge
  left) yaws nose left (Cn_dr < 0).
  The yaw channel keeps the sideslip at zero (coordinated flight: in a crosswind the aircraft
  crabs, it does not slip) and damps the Dutch roll through a washed-out yaw rate.
-->
<system name="vtol_autopilot">

  <property value="0.0">ap/roll-cmd-rad</property>
  <property value="0.0">ap/pitch-cmd-rad</property>
  <property value="0.0">ap/elevator-trim-rad</property>
  <property value="0.0">ap/aileron-trim-rad</property>
  <!-- integrators of the attitude loops: 0 integrate, > 0 hold, < 0 reset to zero -->
  <property value="0.0">ap/fw-integrator-trigger</property>

  <channel name="roll attitude">
    <summer name="ap/roll-error-rad">
      <input>ap/roll-cmd-rad</input>
      <input>-attitude/phi-rad</input>
    </summer>
    <pid name="ap/roll-pi">
      <input>ap/roll-error-rad</input>
      <kp>0.75</kp>
      <ki>0.30</ki>
      <kd>0.0</kd>
      <trigger>ap/fw-integrator-trigger</trigger>
    </pid>
    <fcs_function name="ap/aileron-cmd-rad">
      <function>
        <sum>
          <property>ap/aileron-trim-rad</property>
          <property>ap/roll-pi</property>
          <product><value>-0.05</value><property>velocities/p-rad_sec</property></product>
        </sum>
      </function>
      <clipto><min>-0.35</min><max>0.35</max></clipto>
    </fcs_function>
    <lag_filter name="fcs/surface/aileron-rad">
      <input>ap/aileron-cmd-rad</input>
      <c1>50.0</c1>
    </lag_filter>
  </channel>

  <channel name="pitch attitude">
    <summer name="ap/pitch-error-rad">
      <input>ap/pitch-cmd-rad</input>
      <input>-attitude/theta-rad</input>
    </summer>
    <pid name="ap/pitch-pi">
      <input>ap/pitch-error-rad</input>
      <kp>1.2</kp>
      <ki>0.8</ki>
      <kd>0.0</kd>
      <trigger>ap/fw-integrator-trigger</trigger>
    </pid>
    <fcs_function name="ap/elevator-cmd-rad">
      <function>
        <sum>
          <property>ap/elevator-trim-rad</property>
          <product><value>-1.0</value><property>ap/pitch-pi</property></product>
          <product><value>0.10</value><property>velocities/q-rad_sec</property></product>
        </sum>
      </function>
      <clipto><min>-0.35</min><max>0.35</max></clipto>
    </fcs_function>
    <lag_filter name="fcs/surface/elevator-rad">
      <input>ap/elevator-cmd-rad</input>
      <c1>50.0</c1>
    </lag_filter>
  </channel>

  <channel name="yaw damper and sideslip">
    <washout_filter name="ap/yaw-rate-washout">
      <input>velocities/r-rad_sec</input>
      <c1>1.0</c1>
    </washout_filter>
    <fcs_function name="ap/rudder-cmd-rad">
      <function>
        <sum>
          <product><value>-1.0</value><property>aero/beta-rad</property></product>
          <product><value>0.15</value><property>ap/yaw-rate-washout</property></product>
        </sum>
      </function>
      <clipto><min>-0.35</min><max>0.35</max></clipto>
    </fcs_function>
    <lag_filter name="fcs/surface/rudder-rad">
      <input>ap/rudder-cmd-rad</input>
      <c1>50.0</c1>
    </lag_filter>
  </channel>

</system>
