# Average build, moderate right thoracic curve with marked apical rotation and
# a flat thoracic back; stiffness from the BMI.
name: subject-4
height_m: 1.70
bmi: 24.0
spine:
  curve: thoracic
  cobb_deg: 45
  apex_level: T9
  side: right
  kyphosis_deg: 25
  lordosis_deg: 45
  axial_rotation_deg: 15
breathing:
  amplitude_mm: 4
  rate_hz: 0.25
