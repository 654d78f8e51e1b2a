# A subject outside the built-ins' ranges (heavier, softer, a left lumbar
# curve with more axial rotation, deeper and faster breathing): used to check
# that a scan of an unseen patient works without tuning.
name: heavy-lumbar
height_m: 1.66
bmi: 35.0
tissue_stiffness_N_per_mm: 0.55
spine:
  curve: lumbar
  cobb_deg: 32
  apex_level: L1
  side: left
  kyphosis_deg: 34
  lordosis_deg: 58
  axial_rotation_deg: 10
breathing:
  amplitude_mm: 7
  rate_hz: 0.33
