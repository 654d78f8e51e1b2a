#!/usr/bin/env python3
"""Per-vertebra comparison of a measured volume with the twin's ground truth.

    sonospine measure VOLUME --height H --rows --out DIR/coronal.png
    sonospine subjects --show SUBJECT --ground-truth DIR/truth.json
    python3 scripts/vertebra_table.py DIR/coronal.json DIR/truth.json

For every vertebra whose spinous-process tip lies on the coronal image: the
tip's column (true, detected), its axial rotation (true, recovered at the
tip's row), the vertebral-body centre's column (true, body line at the
centre's row) and the difference in mm, and the vertebra's coronal tilt
against the body line's tangent there. Image tangents grow towards +columns
going down the image, so a tilt of the twin reads with the other sign.
"""
import json
import sys


def solve3(a, b):
    """x with a x = b (3 x 3, Gauss-Jordan with partial pivoting)."""
    m = [list(a[i]) + [b[i]] for i in range(3)]
    for i in range(3):
        p = max(range(i, 3), key=lambda k: abs(m[k][i]))
        m[i], m[p] = m[p], m[i]
        for k in range(3):
            if k != i:
                f = m[k][i] / m[i][i]
                m[k] = [x - f * y for x, y in zip(m[k], m[i])]
    return [m[i][3] / m[i][i] for i in range(3)]


def main(measure_json, truth_json):
    meas = json.load(open(measure_json))
    truth = json.load(open(truth_json))
    g = meas["geometry"]
    rows = meas["curvature"].get("line")
    if not rows:
        sys.exit(f"{measure_json}: no per-row profiles (measure with --rows)")
    axes = [[x * g["column_spacing_mm"] for x in g["column_direction"]],
            [x * g["row_spacing_mm"] for x in g["row_direction"]], g["depth_direction"]]
    a = [[axes[j][i] for j in range(3)] for i in range(3)]

    def pixel(p_m):  # world point (m) -> (column, row, depth mm)
        return solve3(a, [p_m[i] * 1e3 - g["origin_mm"][i] for i in range(3)])

    by_row = {r["row"]: r for r in rows}

    def nearest(row, key):
        for k in sorted(by_row, key=lambda k: abs(k - row)):
            if by_row[k].get(key) is not None:
                return by_row[k][key]
        return None

    def f(x):
        return "%7.1f" % x if x is not None else "      -"

    print("level  tip col (true / detected) | rotation deg (true / est) | body col (true / est, error mm) |"
          " tilt deg (true) / body tangent")
    for v in truth["vertebrae"]:
        tip, centre = pixel(v["spinous_tip_m"]), pixel(v["centre_m"])
        if not 0 <= tip[1] < g["height_px"]:
            continue
        body = nearest(centre[1], "body_col")
        err = (body - centre[0]) * g["column_spacing_mm"] if body is not None else None
        print("%-5s  %s %s | %s %s | %s %s %s | %s %s" % (
            v["level"], f(tip[0]), f(nearest(tip[1], "detected_col")), f(v["axial_rotation_deg"]),
            f(nearest(tip[1], "rotation_deg")), f(centre[0]), f(body), f(err), f(v["coronal_tilt_deg"]),
            f(nearest(centre[1], "body_tangent_deg"))))


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
