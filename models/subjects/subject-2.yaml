# Short, slim volunteer with a left lumbar curve.
name: subject-2
height_m: 1.62
bmi: 19.0
tissue_stiffness_N_per_mm: 2.0
spine:
  curve: lumbar
  cobb_deg: 18
  apex_level: L2
  side: left
  kyphosis_deg: 30
  lordosis_deg: 42
breathing:
  amplitude_mm: 3
  rate_hz: 0.28
