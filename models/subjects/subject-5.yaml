# Short volunteer with thick adipose tissue (measured) and a left thoracolumbar curve.
name: subject-5
height_m: 1.58
bmi: 31.0
fat_thickness_mm: 26
tissue_stiffness_N_per_mm: 0.7
spine:
  curve: thoracic
  cobb_deg: 28
  apex_level: T12
  side: left
  kyphosis_deg: 40
  lordosis_deg: 55
breathing:
  amplitude_mm: 6
  rate_hz: 0.30
