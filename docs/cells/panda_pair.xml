<!--
  Two 7-DOF Franka Emika Panda arms on a table, facing each other 1 m apart (mesh free).

  Inertial parameters (masses, centres of mass, full inertia tensors about the centre of mass
  in each link frame), link offsets, joint axes and joint limits are those of the Panda model
  in MuJoCo Menagerie (github.com/google-deepmind/mujoco_menagerie, franka_emika_panda/panda.xml,
  Apache-2.0), which carries over Franka's published values. This file is written afresh for
  dajax: geoms are simple shapes with no mass and no contact, hinges have no damping and no
  armature (Menagerie's model has armature 0.1 and damping 1 on every joint, left out here),
  and the gripper's two slide joints are removed: its fingers are welded closed to the hand.

  Arm a (the follower) stands at x = -0.5 m facing +x; arm b (the leader) at x = +0.5 m,
  turned by pi about z. Sites a_tool and b_tool: the tool centre point, 0.1034 m along the
  hand's z axis. Site b_contact: where arm a's sensor touches what arm b holds, 0.16 m along
  b's hand axis, turned by pi about x to face arm a. Units SI; gravity -9.81 m/s^2 along z.
-->
<mujoco model="panda_pair">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <default>
    <joint type="hinge" axis="0 0 1" damping="0" armature="0" frictionloss="0"/>
    <geom contype="0" conaffinity="0" mass="0"/>
  </default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <body name="table">
      <geom type="box" size="0.9 0.5 0.02" pos="0 0 -0.02" rgba="0.6 0.5 0.4 1"/>
    </body>
    <!-- arm a: the follower -->
    <body name="a_link0" pos="-0.5 0 0" quat="1 0 0 0">
      <inertial mass="0.629769" pos="-0.041018 -0.00014 0.049974" fullinertia="0.00315 0.00388 0.004285 8.2904e-7 0.00015 8.2299e-6"/>
      <geom type="cylinder" size="0.06 0.05" pos="0 0 0.05" rgba="0.2 0.4 0.8 1"/>
      <body name="a_link1" pos="0 0 0.333">
        <joint name="a_joint1" range="-2.8973 2.8973"/>
        <inertial mass="4.970684" pos="0.003875 0.002081 -0.04762" fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <geom type="capsule" fromto="0 0 -0.333 0 0 0" size="0.045" rgba="0.2 0.4 0.8 1"/>
        <body name="a_link2" quat="1 -1 0 0">
          <joint name="a_joint2" range="-1.7628 1.7628"/>
          <inertial mass="0.646926" pos="-0.003141 -0.02872 0.003495" fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <geom type="capsule" fromto="0 0 0 0 -0.316 0" size="0.045" rgba="0.2 0.4 0.8 1"/>
          <body name="a_link3" pos="0 -0.316 0" quat="1 1 0 0">
            <joint name="a_joint3" range="-2.8973 2.8973"/>
            <inertial mass="3.228604" pos="0.027518 0.039252 -0.066502" fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <geom type="capsule" fromto="0 0 0 0.0825 0 0" size="0.045" rgba="0.2 0.4 0.8 1"/>
            <body name="a_link4" pos="0.0825 0 0" quat="1 1 0 0">
              <joint name="a_joint4" range="-3.0718 -0.0698"/>
              <inertial mass="3.587895" pos="-0.05317 0.104419 0.027454" fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <geom type="capsule" fromto="0 0 0 -0.0825 0.384 0" size="0.045" rgba="0.2 0.4 0.8 1"/>
              <body name="a_link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
                <joint name="a_joint5" range="-2.8973 2.8973"/>
                <inertial mass="1.225946" pos="-0.011953 0.041065 -0.038437" fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <geom type="capsule" fromto="0 0 0 0 0 -0.1" size="0.045" rgba="0.2 0.4 0.8 1"/>
                <body name="a_link6" quat="1 1 0 0">
                  <joint name="a_joint6" range="-0.0175 3.7525"/>
                  <inertial mass="1.666555" pos="0.060149 -0.014117 -0.010517" fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <geom type="capsule" fromto="0 0 0 0.088 0 0" size="0.045" rgba="0.2 0.4 0.8 1"/>
                  <body name="a_link7" pos="0.088 0 0" quat="1 1 0 0">
                    <joint name="a_joint7" range="-2.8973 2.8973"/>
                    <inertial mass="0.735522" pos="0.010517 -0.004252 0.061597" fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <geom type="capsule" fromto="0 0 0 0 0 0.107" size="0.045" rgba="0.2 0.4 0.8 1"/>
                    <body name="a_hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834">
                      <inertial mass="0.73" pos="-0.01 0 0.03" diaginertia="0.001 0.0025 0.0017"/>
                      <geom type="box" size="0.03 0.1 0.03" pos="0 0 0.03" rgba="0.2 0.4 0.8 1"/>
                      <site name="a_tool" pos="0 0 0.1034"/>
                      <body name="a_left_finger" pos="0 0 0.0584">
                        <inertial mass="0.015" pos="0 0 0" diaginertia="2.375e-6 2.375e-6 7.5e-7"/>
                      </body>
                      <body name="a_right_finger" pos="0 0 0.0584" quat="0 0 0 1">
                        <inertial mass="0.015" pos="0 0 0" diaginertia="2.375e-6 2.375e-6 7.5e-7"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <!-- arm b: the leader -->
    <body name="b_link0" pos="0.5 0 0" quat="0 0 0 1">
      <inertial mass="0.629769" pos="-0.041018 -0.00014 0.049974" fullinertia="0.00315 0.00388 0.004285 8.2904e-7 0.00015 8.2299e-6"/>
      <geom type="cylinder" size="0.06 0.05" pos="0 0 0.05" rgba="0.8 0.3 0.2 1"/>
      <body name="b_link1" pos="0 0 0.333">
        <joint name="b_joint1" range="-2.8973 2.8973"/>
        <inertial mass="4.970684" pos="0.003875 0.002081 -0.04762" fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <geom type="capsule" fromto="0 0 -0.333 0 0 0" size="0.045" rgba="0.8 0.3 0.2 1"/>
        <body name="b_link2" quat="1 -1 0 0">
          <joint name="b_joint2" range="-1.7628 1.7628"/>
          <inertial mass="0.646926" pos="-0.003141 -0.02872 0.003495" fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <geom type="capsule" fromto="0 0 0 0 -0.316 0" size="0.045" rgba="0.8 0.3 0.2 1"/>
          <body name="b_link3" pos="0 -0.316 0" quat="1 1 0 0">
            <joint name="b_joint3" range="-2.8973 2.8973"/>
            <inertial mass="3.228604" pos="0.027518 0.039252 -0.066502" fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <geom type="capsule" fromto="0 0 0 0.0825 0 0" size="0.045" rgba="0.8 0.3 0.2 1"/>
            <body name="b_link4" pos="0.0825 0 0" quat="1 1 0 0">
              <joint name="b_joint4" range="-3.0718 -0.0698"/>
              <inertial mass="3.587895" pos="-0.05317 0.104419 0.027454" fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <geom type="capsule" fromto="0 0 0 -0.0825 0.384 0" size="0.045" rgba="0.8 0.3 0.2 1"/>
              <body name="b_link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
                <joint name="b_joint5" range="-2.8973 2.8973"/>
                <inertial mass="1.225946" pos="-0.011953 0.041065 -0.038437" fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <geom type="capsule" fromto="0 0 0 0 0 -0.1" size="0.045" rgba="0.8 0.3 0.2 1"/>
                <body name="b_link6" quat="1 1 0 0">
                  <joint name="b_joint6" range="-0.0175 3.7525"/>
                  <inertial mass="1.666555" pos="0.060149 -0.014117 -0.010517" fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <geom type="capsule" fromto="0 0 0 0.088 0 0" size="0.045" rgba="0.8 0.3 0.2 1"/>
                  <body name="b_link7" pos="0.088 0 0" quat="1 1 0 0">
                    <joint name="b_joint7" range="-2.8973 2.8973"/>
                    <inertial mass="0.735522" pos="0.010517 -0.004252 0.061597" fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <geom type="capsule" fromto="0 0 0 0 0 0.107" size="0.045" rgba="0.8 0.3 0.2 1"/>
                    <body name="b_hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834">
                      <inertial mass="0.73" pos="-0.01 0 0.03" diaginertia="0.001 0.0025 0.0017"/>
                      <geom type="box" size="0.03 0.1 0.03" pos="0 0 0.03" rgba="0.8 0.3 0.2 1"/>
                      <site name="b_tool" pos="0 0 0.1034"/>
                      <site name="b_contact" pos="0 0 0.16" quat="0 1 0 0"/>
                      <body name="b_left_finger" pos="0 0 0.0584">
                        <inertial mass="0.015" pos="0 0 0" diaginertia="2.375e-6 2.375e-6 7.5e-7"/>
                      </body>
                      <body name="b_right_finger" pos="0 0 0.0584" quat="0 0 0 1">
                        <inertial mass="0.015" pos="0 0 0" diaginertia="2.375e-6 2.375e-6 7.5e-7"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
