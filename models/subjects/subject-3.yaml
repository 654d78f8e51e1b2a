# Tall, overweight volunteer with a double major curve (right thoracic, left lumbar).
name: subject-3
height_m: 1.85
bmi: 27.5
tissue_stiffness_N_per_mm: 1.0
spine:
  curve: double
  cobb_deg: 35
  apex_level: T7
  side: right
  secondary_cobb_deg: 28
  secondary_apex_level: L2
  kyphosis_deg: 32
  lordosis_deg: 50
breathing:
  amplitude_mm: 5
  rate_hz: 0.22
