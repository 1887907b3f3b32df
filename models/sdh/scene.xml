<mujoco model="sdh2 scene">
  <include file="sdh.xml"/>
  <statistic center="0 0 0.15" extent="0.4"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" pos="0 0 -0.1" rgba="0.8 0.8 0.8 1"/>
  </worldbody>
</mujoco>
