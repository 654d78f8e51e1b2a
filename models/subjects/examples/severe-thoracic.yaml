# A thin patient with a severe right thoracic curve (58 deg, apex T8): the planner
# must find a spine that runs far from the sweep start's midline.
name: severe-thoracic
height_m: 1.60
bmi: 17
fat_thickness_mm: 4
spine:
  curve: thoracic
  cobb_deg: 58
  apex_level: T8
  side: right
breathing:
  amplitude_mm: 4
  rate_hz: 0.25
