<!-- nmpc-gap's planar two-link arm reaching around an obstacle (ArmObstacleFamily).
     Horizontal plane (no gravity), hinge joints about z, torque motors.
     The obstacle and the target are mocap bodies: the closed loop places them per scenario;
     in the model's own state they are parked far away (z = 5), so the planner's rollouts
     never touch the obstacle and the MPC's constraint keeps the arm clear of it.
     Only arm-obstacle contact is possible (links contype 1 / conaffinity 0, obstacle
     contype 0 / conaffinity 1), so any contact in the closed loop is a collision. -->
<mujoco model="nmpc-gap planar arm">
  <compiler angle="radian"/>
  <option timestep="0.01" gravity="0 0 0" integrator="implicitfast"/>
  <visual>
    <global offwidth="480" offheight="480"/>
  </visual>
  <default>
    <joint type="hinge" axis="0 0 1" damping="0.4" armature="0.005"/>
    <geom contype="1" conaffinity="0" rgba="0.3 0.5 0.8 1"/>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="64" height="64" rgb1="0.92 0.92 0.92"
             rgb2="0.82 0.82 0.82"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light pos="0 0 2" dir="0 0 -1"/>
    <geom name="table" type="plane" size="0.7 0.7 0.01" pos="0 0 -0.05" material="grid"
          contype="0" conaffinity="0"/>
    <geom name="base" type="cylinder" size="0.03 0.03" contype="0" conaffinity="0"
          rgba="0.2 0.2 0.2 1"/>
    <body name="link1">
      <joint name="shoulder"/>
      <geom name="link1" type="capsule" fromto="0 0 0 0.25 0 0" size="0.02" mass="0.5"/>
      <body name="link2" pos="0.25 0 0">
        <joint name="elbow"/>
        <geom name="link2" type="capsule" fromto="0 0 0 0.25 0 0" size="0.02" mass="0.3"/>
        <site name="tip" pos="0.25 0 0" size="0.01"/>
      </body>
    </body>
    <body name="obstacle" mocap="true" pos="0 0 5">
      <geom name="obstacle" type="cylinder" size="0.05 0.04" contype="0" conaffinity="1"
            rgba="0.85 0.25 0.2 1"/>
    </body>
    <body name="target" mocap="true" pos="0 0 5">
      <geom name="target" type="sphere" size="0.02" contype="0" conaffinity="0"
            rgba="0.2 0.75 0.3 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="shoulder" ctrlrange="-1 1" gear="0.8"/>
    <motor name="elbow" joint="elbow" ctrlrange="-1 1" gear="0.4"/>
  </actuator>
  <sensor>
    <framepos name="tip" objtype="site" objname="tip"/>
  </sensor>
</mujoco>
