<!-- A six-joint arm with a two-finger gripper, written for kinchain's tests: degree angles
     (MJCF's default), default classes with childclass, an off-origin hinge, a joint ref, sites,
     and fingers coupled by an equality constraint. -->
<mujoco model="arm6">
  <compiler angle="degree" autolimits="true"/>
  <default>
    <geom size="0.03" type="sphere"/>
    <default class="arm">
      <joint axis="0 0 1" range="-170 170" damping="1"/>
      <default class="pitch"><joint axis="0 1 0" range="-120 120"/></default>
    </default>
    <default class="finger"><joint type="slide" axis="0 1 0" range="0 0.04"/></default>
  </default>
  <worldbody>
    <body name="base" pos="0 0 0.1" childclass="arm">
      <geom/>
      <body name="link1" pos="0 0 0.2">
        <geom/><joint name="j1"/>
        <body name="link2" pos="0 0.05 0.1" euler="0 0 90">
          <geom/><joint name="j2" class="pitch" ref="10"/>
          <body name="link3" pos="0.4 0 0" quat="0.7071068 0 0 0.7071068">
            <geom/><joint name="j3" class="pitch" pos="0 0 0.02"/>
            <body name="link4" pos="0.35 0 0" xyaxes="0 1 0 0 0 1">
              <geom/><joint name="j4"/>
              <body name="link5" pos="0 0 0.1" axisangle="1 0 0 -90">
                <geom/><joint name="j5" range="-115 115"/>
                <body name="link6" pos="0 0 0.08" zaxis="0 -1 0">
                  <geom/><joint name="j6" range="-350 350"/>
                  <site name="tcp" pos="0 0 0.12"/>
                  <body name="left_finger" pos="0 0.01 0.06" childclass="finger">
                    <geom/><joint name="finger_l"/>
                  </body>
                  <body name="right_finger" pos="0 -0.01 0.06" quat="0 0 0 1" childclass="finger">
                    <geom/><joint name="finger_r"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <joint joint1="finger_r" joint2="finger_l" polycoef="0 1 0 0 0"/>
  </equality>
</mujoco>
