# A stiff back (3 N/mm) with deep fast breathing (10 mm at 0.4 Hz): about 30 N
# peak to peak of breathing force at a fixed probe (the velocity-mode breathing feed-forward must cancel 95 % of it).
name: stiff-breathing
height_m: 1.70
bmi: 21
fat_thickness_mm: 5
tissue_stiffness_N_per_mm: 3.0
spine:
  curve: thoracic
  cobb_deg: 30
  apex_level: T8
  side: right
breathing:
  amplitude_mm: 10
  rate_hz: 0.4
