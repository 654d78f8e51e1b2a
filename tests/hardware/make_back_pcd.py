#!/usr/bin/env python3
"""Writes an ASCII PCD of an analytic back (a rounded surface with a 3 mm midline
groove at x = 0.334 m, skin top at z = 0.15 m in the robot base frame), as a
camera 0.6 m above it looking down would see it (camera frame, metres):
camera pose 0.334,0,0.75,0,0.7071068,0.7071068,0. Usage: make_back_pcd.py OUT.pcd"""
import math
import sys

t = (0.334, 0.0, 0.75)
pts = []
for i in range(106):
    x = 0.23 + 0.002 * i
    for j in range(81):
        y = -0.08 + 0.002 * j
        dx = x - 0.334
        z = 0.15 - 0.4 * dx * dx - 0.003 * math.exp(-dx * dx / (2 * 0.008 ** 2)) - 0.05 * y * y
        px, py, pz = x - t[0], y - t[1], z - t[2]
        pts.append((py, px, -pz))  # R^T (p - t) with R = [[0,1,0],[1,0,0],[0,0,-1]]
with open(sys.argv[1], "w") as f:
    f.write("VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH %d\nHEIGHT 1\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS %d\nDATA ascii\n" % (len(pts), len(pts)))
    for p in pts:
        f.write("%.6f %.6f %.6f\n" % p)
