# Very tall, thin volunteer with a double curve whose lumbar part is the larger one.
name: subject-6
height_m: 1.92
bmi: 17.5
tissue_stiffness_N_per_mm:
  base: 2.4
  bone_gain: 1.5
spine:
  curve: double
  cobb_deg: 24
  apex_level: T6
  side: right
  secondary_cobb_deg: 30
  secondary_apex_level: L3
  kyphosis_deg: 45
  lordosis_deg: 40
breathing:
  amplitude_mm: 3.5
  rate_hz: 0.20
