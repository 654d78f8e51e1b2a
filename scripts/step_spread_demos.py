#!/usr/bin/env python3
"""Demonstrations of known variance structure for `sonospine learn` (docs/impedance.md, section 3).

  scripts/step_spread_demos.py generate N OUT_PREFIX ['{"tau": 0.6, "lo": 0.001, "ratio": 6, "sharp": 0.05, "amp": 0.01}']
      writes OUT_PREFIX0 .. OUT_PREFIX{N-1}, each 5 demo_*.csv of 200 samples at 0.05 s (seed = index):
      lateral spread lo (m) over the first half of the sweep and `ratio` times that over the
      second (a logistic step of width `sharp` in progress), deviations with correlation time
      `tau` (s), a lateral bend of `amp` (m), a pace variation, orientation spread 0.02 rad.
  scripts/step_spread_demos.py ratio IMPEDANCE.json
      prints K of each model and the mean lateral position stiffness over the first 40 % of
      the sweep divided by that over the last 40 %.
Standard library only; the same construction as tests/lfd/synthetic_demos.hpp stepSpreadDemos().
"""
import json
import math
import os
import random
import sys


def smooth(rng, n, dt, tau):
    a = math.exp(-dt / tau)
    x, s = [0.0] * n, rng.gauss(0, 1)
    for i in range(n):
        s = a * s + math.sqrt(1 - a * a) * rng.gauss(0, 1)
        x[i] = s
    for i in range(n - 2, -1, -1):
        x[i] = a * x[i + 1] + (1 - a) * x[i]
    m = sum(x) / n
    sd = math.sqrt(sum((v - m) ** 2 for v in x) / n)
    return [(v - m) / sd for v in x]


def generate(out, seed, tau=0.6, lo=1e-3, ratio=6.0, sharp=0.05, amp=0.01):
    os.makedirs(out, exist_ok=True)
    rng, n, dt = random.Random(seed), 200, 0.05
    for m in range(5):
        t = [i * dt for i in range(n + 1)]
        d = [x / t[-1] for x in t]
        sig = [lo * (1 + (ratio - 1) / (1 + math.exp(-(x - 0.5) / sharp))) for x in d]
        ex = smooth(rng, n + 1, dt, tau)
        er = [smooth(rng, n + 1, dt, tau) for _ in range(3)]
        ep = smooth(rng, n + 1, dt, 2 * tau)
        px = [amp * math.sin(math.pi * d[i]) + sig[i] * ex[i] for i in range(n + 1)]
        px = [v - px[0] for v in px]
        py = [0.25 * d[i] + 0.002 * ep[i] * math.sin(math.pi * d[i]) for i in range(n + 1)]
        r = [[0.02 * math.sin(math.pi * d[i]) + 0.02 * e[i] for i in range(n + 1)] for e in er]
        r = [[v - x[0] for v in x] for x in r]
        with open(f"{out}/demo_{m + 1}.csv", "w") as f:
            f.write("t,px,py,vx,vy,wx,wy,wz,rx,ry,rz,fz\n")
            for i in range(n):
                row = [t[i], px[i], py[i], (px[i + 1] - px[i]) / dt, (py[i + 1] - py[i]) / dt]
                row += [(x[i + 1] - x[i]) / dt for x in r] + [x[i] for x in r] + [10 + 0.5 * rng.gauss(0, 1)]
                f.write(",".join(repr(float(v)) for v in row) + "\n")


def ratio(path):
    j = json.load(open(path))
    kp = [m[0][0] for m in j["schedule"]["kp_position"]]
    n = len(kp)
    first, last = kp[: int(0.4 * n)], kp[int(0.6 * n) + 1:]
    print("k %s first40 %.0f last40 %.0f ratio %.2f" % ([m["k"] for m in j.get("models", [])],
          sum(first) / len(first), sum(last) / len(last), (sum(first) / len(first)) / (sum(last) / len(last))))


if __name__ == "__main__":
    if len(sys.argv) >= 4 and sys.argv[1] == "generate":
        kw = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
        for s in range(int(sys.argv[2])):
            generate(f"{sys.argv[3]}{s}", s, **kw)
    elif len(sys.argv) == 3 and sys.argv[1] == "ratio":
        ratio(sys.argv[2])
    else:
        sys.exit(__doc__)
