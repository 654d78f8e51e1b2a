# Example subject outside the built-ins (used by scripts/curvature_table.sh):
# average height, overweight, a moderate right lumbar curve.
name: lumbar-right-32
height_m: 1.74
bmi: 26.5
tissue_stiffness_N_per_mm: 1.2
spine:
  curve: lumbar
  cobb_deg: 32
  apex_level: L2
  side: right
  kyphosis_deg: 36
  lordosis_deg: 50
breathing:
  amplitude_mm: 5
  rate_hz: 0.25
