<!-- The two-robot scene: a template that matsm.envs.two_robot fills in from TwoRobotConfig
     (string.Template: each placeholder, a dollar sign and a name, is one of its values, in SI
     units and radians).
     Collision bits: 1 floor, platform and object; 2 the left arm; 4 the right arm. The
     object's conaffinity 7 meets all of them; each arm meets the object and the other arm,
     never the platform, the floor or itself. The bases are visual only. -->
<mujoco model="two_robot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="$timestep" integrator="implicitfast" solver="Newton" cone="pyramidal"/>

  <default>
    <geom condim="3" friction="$friction 0.005 0.0001" contype="1" conaffinity="1"/>
    <joint type="hinge" axis="0 0 1" damping="$damping"/>
    <motor ctrlrange="-1 1" ctrllimited="true" gear="$gear"/>
    <default class="base">
      <geom type="capsule" size="0.03" contype="0" conaffinity="0" rgba="0.3 0.3 0.3 1"/>
    </default>
    <default class="left">
      <geom type="capsule" size="$link_radius" contype="2" conaffinity="4" rgba="0.2 0.4 0.9 1"/>
    </default>
    <default class="right">
      <geom type="capsule" size="$link_radius" contype="4" conaffinity="2" rgba="0.9 0.3 0.2 1"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <camera name="view" pos="0 -1.6 1.7" xyaxes="1 0 0 0 0.7 0.7" fovy="45"/>
    <camera name="top" pos="0 0 2.2" xyaxes="1 0 0 0 1 0" fovy="40"/>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="0.8 0.8 0.8 1"/>
    <geom name="platform" type="box" pos="0 0 $platform_z" size="$table_hx $table_hy $platform_hz"
          rgba="0.6 0.5 0.4 1"/>

    <body name="object" pos="0 0 $arm_z">
      <freejoint name="object"/>
      <geom name="object" type="box" size="$object_half $object_half $object_half" mass="$object_mass"
            conaffinity="7" rgba="0.2 0.8 0.3 1"/>
      <site name="object"/>
    </body>

    <body name="left_base" pos="-$base_x 0 $arm_z" euler="0 0 $left_yaw">
      <geom class="base" fromto="0 0 -$arm_z 0 0 0"/>
      <body name="left_upper">
        <joint name="left_shoulder" range="$shoulder_low $shoulder_high"/>
        <geom name="left_upper" class="left" fromto="0 0 0 $upper 0 0" mass="$upper_mass"/>
        <site name="left_upper" pos="$upper_mid 0 0"/>
        <body name="left_lower" pos="$upper 0 0">
          <joint name="left_elbow" range="-$elbow_limit $elbow_limit"/>
          <geom name="left_lower" class="left" fromto="0 0 0 $lower 0 0" mass="$lower_mass"/>
          <geom name="left_hand" class="left" type="sphere" pos="$lower 0 0" size="$hand_radius" mass="$hand_mass"/>
          <site name="left_lower" pos="$lower_mid 0 0"/>
          <site name="left_hand" pos="$lower 0 0"/>
        </body>
      </body>
    </body>

    <body name="right_base" pos="$base_x 0 $arm_z" euler="0 0 $right_yaw">
      <geom class="base" fromto="0 0 -$arm_z 0 0 0"/>
      <body name="right_upper">
        <joint name="right_shoulder" range="$shoulder_low $shoulder_high"/>
        <geom name="right_upper" class="right" fromto="0 0 0 $upper 0 0" mass="$upper_mass"/>
        <site name="right_upper" pos="$upper_mid 0 0"/>
        <body name="right_lower" pos="$upper 0 0">
          <joint name="right_elbow" range="-$elbow_limit $elbow_limit"/>
          <geom name="right_lower" class="right" fromto="0 0 0 $lower 0 0" mass="$lower_mass"/>
          <geom name="right_hand" class="right" type="sphere" pos="$lower 0 0" size="$hand_radius" mass="$hand_mass"/>
          <site name="right_lower" pos="$lower_mid 0 0"/>
          <site name="right_hand" pos="$lower 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- in the order of the actions: [left (shoulder, elbow), right (shoulder, elbow)] -->
  <actuator>
    <motor name="left_shoulder" joint="left_shoulder"/>
    <motor name="left_elbow" joint="left_elbow"/>
    <motor name="right_shoulder" joint="right_shoulder"/>
    <motor name="right_elbow" joint="right_elbow"/>
  </actuator>

  <sensor>
    <jointpos name="left_shoulder" joint="left_shoulder"/>
    <jointpos name="left_elbow" joint="left_elbow"/>
    <framepos name="left_upper_pos" objtype="site" objname="left_upper"/>
    <framelinvel name="left_upper_vel" objtype="site" objname="left_upper"/>
    <frameangvel name="left_upper_angvel" objtype="site" objname="left_upper"/>
    <framepos name="left_lower_pos" objtype="site" objname="left_lower"/>
    <framelinvel name="left_lower_vel" objtype="site" objname="left_lower"/>
    <frameangvel name="left_lower_angvel" objtype="site" objname="left_lower"/>
    <framepos name="left_hand_pos" objtype="site" objname="left_hand"/>
    <jointpos name="right_shoulder" joint="right_shoulder"/>
    <jointpos name="right_elbow" joint="right_elbow"/>
    <framepos name="right_upper_pos" objtype="site" objname="right_upper"/>
    <framelinvel name="right_upper_vel" objtype="site" objname="right_upper"/>
    <frameangvel name="right_upper_angvel" objtype="site" objname="right_upper"/>
    <framepos name="right_lower_pos" objtype="site" objname="right_lower"/>
    <framelinvel name="right_lower_vel" objtype="site" objname="right_lower"/>
    <frameangvel name="right_lower_angvel" objtype="site" objname="right_lower"/>
    <framepos name="right_hand_pos" objtype="site" objname="right_hand"/>
    <framepos name="object_pos" objtype="site" objname="object"/>
    <framequat name="object_quat" objtype="site" objname="object"/>
    <framelinvel name="object_vel" objtype="site" objname="object"/>
  </sensor>
</mujoco>
