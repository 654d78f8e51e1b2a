<!-- Digital-twin scene: the xArm 6 with FT300 and probe (models/xarm6/xarm6.xml,
     included unchanged), a patient table and a heightfield that shows the
     subject's back in a viewer. Nothing here collides: the probe-tissue
     contact is the explicit tissue model of src/sonospine/sim (tissue.hpp),
     applied through xfrc_applied. The twin fills the heightfield from the
     subject's analytic skin and moves the table/heightfield geoms to it.
     World layout: docs/subjects.md. -->
<mujoco model="sonospine_twin">
  <include file="../xarm6/xarm6.xml"/>
  <asset>
    <hfield name="back" nrow="161" ncol="101" size="0.25 0.60 0.30 0.005"/>
  </asset>
  <worldbody>
    <light name="top" pos="0.4 0 1.5" dir="0 0 -1" directional="true"/>
    <geom name="table" type="box" size="0.30 0.80 0.02" pos="0.40 0 -0.27" rgba="0.55 0.55 0.6 1"
          contype="0" conaffinity="0"/>
    <geom name="back" type="hfield" hfield="back" pos="0.40 0 -0.25" rgba="0.93 0.76 0.65 1"
          contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
