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
# Timing: the parts add up to the command's wall time, and real_time_factor is
# simulated time over it (images, reconstruction and report included).
t = s["timing"]
parts = t["parts_s"]
for name in ("setup", "physics", "control", "images", "session_other", "reconstruction", "measurement", "report", "other"):
    if not (name in parts and parts[name] >= 0):
        sys.exit("timing.parts_s.%s missing or negative: %s" % (name, json.dumps(t)))
measured = sum(v for k, v in parts.items() if k != "other")  # timed separately: none may be counted twice
if not (measured <= 1.01 * t["command_wall_s"] and abs(measured + parts["other"] - t["command_wall_s"]) < 1e-6):
    sys.exit("timing parts do not add up to the command's wall time: %s" % json.dumps(t))
if abs(t["real_time_factor"] - t["simulated_s"] / t["command_wall_s"]) > 1e-9 * t["real_time_factor"]:
    sys.exit("timing.real_time_factor is not simulated_s / command_wall_s: %s" % json.dumps(t))
if not (t["control_real_time_factor"] >= t["session_real_time_factor"] >= t["real_time_factor"] > 0):
    sys.exit("real-time factors out of order: %s" % json.dumps(t))
if not all(t["images_s"][k] >= 0 for k in ("render", "detect", "record")) or t["images_s"]["render"] <= 0:
    sys.exit("timing.images_s: %s" % json.dumps(t))
if not math.isfinite(s["curvature"]["true_deg"]):
    sys.exit("no true curvature")
print("summary ok")
