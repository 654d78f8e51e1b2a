# An obese back (BMI 38, 46 mm of fat): the spinous process is deep and faint.
name: obese
height_m: 1.70
bmi: 38
fat_thickness_mm: 46
spine:
  curve: lumbar
  cobb_deg: 25
  apex_level: L2
  side: left
breathing:
  amplitude_mm: 5
  rate_hz: 0.3
