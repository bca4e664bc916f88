<mujoco model="jaxgait_sagittal7">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.00025" integrator="Euler" gravity="0 0 -9.81">
    <flag constraint="disable" contact="disable"/>
  </option>
  <default>
    <geom contype="0" conaffinity="0" density="0"/>
    <joint limited="false" damping="0" armature="0"/>
  </default>
  <worldbody>
    <geom name="ground" type="plane" size="50 2 0.1" rgba="0.85 0.85 0.8 1"/>
    <light pos="0 -3 4" dir="0 1 -1"/>
    <body name="hat" pos="0 0 0.8745">
      <joint name="root_x" type="slide" axis="1 0 0"/>
      <joint name="root_z" type="slide" axis="0 0 1"/>
      <joint name="pitch" type="hinge" axis="0 1 0"/>
      <inertial mass="38.4426" pos="0 0 0.297475" diaginertia="2.13564 2.13564 2.13564"/>
      <geom type="capsule" fromto="0 0 0 0 0 0.4752" size="0.07" rgba="0.6 0.6 0.6 1"/>
      <geom type="sphere" pos="0 0 0.5952" size="0.1" rgba="0.6 0.6 0.6 1"/>
      <site name="trunk_com" pos="0 0 0.297475" size="0.02"/>

      <body name="thigh_r" pos="0 -0.1 0">
        <joint name="hip_r" type="hinge" axis="0 -1 0"/>
        <inertial mass="5.67" pos="0 0 -0.17504" diaginertia="0.0966692 0.0966692 0.0966692"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.40425" size="0.045" rgba="0.8 0.3 0.3 1"/>
        <body name="shank_r" pos="0 0 -0.40425">
          <joint name="knee_r" type="hinge" axis="0 1 0"/>
          <inertial mass="2.63655" pos="0 0 -0.175755" diaginertia="0.0396176 0.0396176 0.0396176"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.4059" size="0.035" rgba="0.8 0.3 0.3 1"/>
          <body name="foot_r" pos="0 0 -0.4059">
            <joint name="ankle_r" type="hinge" axis="0 -1 0"/>
            <inertial mass="0.82215" pos="0.051414 0 -0.032175" diaginertia="0.0116679 0.0116679 0.0116679"/>
            <geom type="capsule" fromto="-0.047652 0 -0.06435 0.15048 0 -0.06435" size="0.02" rgba="0.8 0.3 0.3 1"/>
            <geom type="capsule" fromto="0 0 0 -0.047652 0 -0.06435" size="0.02" rgba="0.8 0.3 0.3 1"/>
            <site name="heel_r" pos="-0.047652 0 -0.06435" size="0.01"/>
            <site name="ball_r" pos="0.15048 0 -0.06435" size="0.01"/>
          </body>
        </body>
      </body>

      <body name="thigh_l" pos="0 0.1 0">
        <joint name="hip_l" type="hinge" axis="0 -1 0"/>
        <inertial mass="5.67" pos="0 0 -0.17504" diaginertia="0.0966692 0.0966692 0.0966692"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.40425" size="0.045" rgba="0.3 0.3 0.8 1"/>
        <body name="shank_l" pos="0 0 -0.40425">
          <joint name="knee_l" type="hinge" axis="0 1 0"/>
          <inertial mass="2.63655" pos="0 0 -0.175755" diaginertia="0.0396176 0.0396176 0.0396176"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.4059" size="0.035" rgba="0.3 0.3 0.8 1"/>
          <body name="foot_l" pos="0 0 -0.4059">
            <joint name="ankle_l" type="hinge" axis="0 -1 0"/>
            <inertial mass="0.82215" pos="0.051414 0 -0.032175" diaginertia="0.0116679 0.0116679 0.0116679"/>
            <geom type="capsule" fromto="-0.047652 0 -0.06435 0.15048 0 -0.06435" size="0.02" rgba="0.3 0.3 0.8 1"/>
            <geom type="capsule" fromto="0 0 0 -0.047652 0 -0.06435" size="0.02" rgba="0.3 0.3 0.8 1"/>
            <site name="heel_l" pos="-0.047652 0 -0.06435" size="0.01"/>
            <site name="ball_l" pos="0.15048 0 -0.06435" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
