<!--
  FR5-like 6-DoF arm, written by the autochem project from the published
  kinematic facts of the FAIRINO FR5 URDF (joint origins, axes, limits).
  This file is the single arm description: services/sim includes it in the
  lab scene and services/planner builds its kinematic chain from it, so the
  two can never disagree (tests/test_arm_description.py checks that).

  Kinematics (fixed facts; do not edit without updating the tests):
    every joint axis is local z
    j1 at the base origin
    j2 at z 0.152, rpy (pi/2, 0, 0)     -> quat (0.7071068, 0.7071068, 0, 0)
    j3 at x -0.425
    j4 at x -0.39501
    j5 at z 0.1021, rpy (pi/2, 0, 0)
    j6 at z 0.102, rpy (-pi/2, 0, 0)    -> quat (0.7071068, -0.7071068, 0, 0)
    flange 0.100 along the j6 frame's z
  Limits (rad): j1, j5, j6 +-3.0543; j2, j4 -4.6251..1.4835; j3 +-2.8274.
  Geometry is capsules (visual and collision); the planner uses its own
  sphere model. Masses are rough figures for a 5 kg-payload cobot.
-->
<mujoco model="fr5">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="fr5">
      <joint axis="0 0 1" damping="2.0" armature="0.1"/>
      <geom type="capsule" rgba="0.85 0.85 0.88 1" contype="0" conaffinity="0" group="1"/>
      <position kp="2000" kv="120" forcerange="-300 300"/>
    </default>
  </default>
  <worldbody>
    <body name="fr5_base" childclass="fr5">
      <geom name="fr5_base_geom" type="cylinder" size="0.075 0.04" pos="0 0 0.04" mass="4.0"/>
      <body name="fr5_link1" pos="0 0 0">
        <joint name="j1" range="-3.0543 3.0543"/>
        <inertial pos="0 0 0.08" mass="4.6" diaginertia="0.012 0.012 0.009"/>
        <geom name="fr5_link1_geom" size="0.065" fromto="0 0 0.05 0 0 0.152"/>
        <body name="fr5_link2" pos="0 0 0.152" quat="0.70710678 0.70710678 0 0">
          <joint name="j2" range="-4.6251 1.4835"/>
          <inertial pos="-0.2125 0 0.138" mass="9.8" diaginertia="0.02 0.22 0.22"/>
          <geom name="fr5_link2_joint" size="0.065" fromto="0 0 0.07 0 0 0.2"/>
          <geom name="fr5_link2_geom" size="0.058" fromto="-0.02 0 0.138 -0.405 0 0.138"/>
          <body name="fr5_link3" pos="-0.425 0 0">
            <joint name="j3" range="-2.8274 2.8274"/>
            <inertial pos="-0.19 0 0.02" mass="2.7" diaginertia="0.004 0.08 0.08"/>
            <geom name="fr5_link3_joint" size="0.055" fromto="0 0 0.0 0 0 0.138"/>
            <geom name="fr5_link3_geom" size="0.048" fromto="-0.02 0 0.02 -0.375 0 0.02"/>
            <body name="fr5_link4" pos="-0.39501 0 0">
              <joint name="j4" range="-4.6251 1.4835"/>
              <inertial pos="0 0 0.06" mass="1.2" diaginertia="0.0015 0.0015 0.001"/>
              <geom name="fr5_link4_geom" size="0.045" fromto="0 0 0.02 0 0 0.13"/>
              <body name="fr5_link5" pos="0 0 0.1021" quat="0.70710678 0.70710678 0 0">
                <joint name="j5" range="-3.0543 3.0543"/>
                <inertial pos="0 0 0.05" mass="1.2" diaginertia="0.0015 0.0015 0.001"/>
                <geom name="fr5_link5_geom" size="0.045" fromto="0 0 0.0 0 0 0.09"/>
                <body name="fr5_link6" pos="0 0 0.102" quat="0.70710678 -0.70710678 0 0">
                  <joint name="j6" range="-3.0543 3.0543"/>
                  <inertial pos="0 0 0.07" mass="0.4" diaginertia="0.0004 0.0004 0.0003"/>
                  <geom name="fr5_link6_geom" type="cylinder" size="0.04 0.04" pos="0 0 0.06"/>
                  <site name="flange" pos="0 0 0.1" size="0.01" rgba="1 0 0 1"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position class="fr5" name="a1" joint="j1"/>
    <position class="fr5" name="a2" joint="j2"/>
    <position class="fr5" name="a3" joint="j3"/>
    <position class="fr5" name="a4" joint="j4"/>
    <position class="fr5" name="a5" joint="j5"/>
    <position class="fr5" name="a6" joint="j6"/>
  </actuator>
</mujoco>
