"""Checks that a summary.json has every key of the file contract (docs/DESIGN.md section 10)."""
import json
import math
import sys

KEYS = ["force.rms_error_N", "force.max_abs_error_N", "force.max_N",
        "force_sensor.rms_error_N", "force_sensor.max_abs_error_N", "force_sensor.max_N",
        "pose.lateral_rms_mm", "pose.orientation_rms_deg",
        "centering.offset_rms_mm", "centering.detected_fraction",
        "curvature.estimated_deg", "curvature.true_deg",
        "timing.real_time_factor", "timing.control_step_us_median", "timing.qp_us_median",
        "safety.aborted", "safety.events", "frames"]

s = json.load(open(sys.argv[1]))
missing = []
for k in KEYS:
    node = s
    for part in k.split("."):
        if not isinstance(node, dict) or part not in node:
            missing.append(k)
            break
        node = node[part]
if missing:
    sys.exit("missing keys: " + ", ".join(missing))
if not (s["force"]["max_abs_error_N"] < 2.0 and s["frames"] > 0 and s["timing"]["real_time_factor"] > 1):
    sys.exit("implausible figures: %s" % json.dumps(s))
if not math.isfinite(s["curvature"]["true_deg"]):
    sys.exit("no true curvature")
print("summary ok")
