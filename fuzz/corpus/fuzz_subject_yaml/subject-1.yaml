# Tall, lean volunteer with a mild right thoracic curve.
name: subject-1
height_m: 1.78
bmi: 21.5
tissue_stiffness_N_per_mm: 1.6
spine:
  curve: thoracic
  cobb_deg: 22
  apex_level: T8
  side: right
  kyphosis_deg: 38
  lordosis_deg: 48
breathing:
  amplitude_mm: 4
  rate_hz: 0.25
