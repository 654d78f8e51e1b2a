# Rigid-mounted spine phantom: stiff gel over a mildly curved spine, no breathing.
name: phantom
phantom: true
height_m: 1.70
bmi: 22.0
fat_thickness_mm: 8
tissue_stiffness_N_per_mm:
  base: 4.0
  bone_gain: 0.5
spine:
  curve: thoracic
  cobb_deg: 18
  apex_level: T8
  side: right
  kyphosis_deg: 30
  lordosis_deg: 35
  axial_rotation_deg: 5
