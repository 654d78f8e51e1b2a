#!/usr/bin/env python3
"""Runs `sonospine bench --quick --json` and checks the shape of its JSON (not the timings).

  check_bench_json.py BIN
"""
import json
import math
import subprocess
import sys

REQUIRED = {
    "model_update": None,
    "qp_solve": None,
    "control_step": None,
    "twin_step": "real-time factor",
    "bmode_frame": "frames/s",
    "detector_classical": "frames/s",
    "reconstruction_frame": "frames/s",
    "scan": "real-time factor",
}
OPTIONAL = {"detector_heatmap": "frames/s"}


def positive(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def check(doc):
    problems = []
    for key, kind in (("command", str), ("quick", bool), ("machine", dict), ("results", list), ("skipped", list)):
        if not isinstance(doc.get(key), kind):
            problems.append(f"top-level '{key}' missing or not {kind.__name__}")
    if problems:
        return problems
    if doc["quick"] is not True:
        problems.append("quick is not true for --quick")
    if not positive(doc.get("wall_s")) or doc["wall_s"] > 60:
        problems.append(f"wall_s {doc.get('wall_s')!r} is not a duration under a minute")
    for key in ("cpu", "threads", "optimised", "compiler"):
        if key not in doc["machine"]:
            problems.append(f"machine.{key} missing")

    ids = [r.get("id") for r in doc["results"]]
    if len(set(ids)) != len(ids):
        problems.append(f"duplicate ids: {ids}")
    skipped = {s.get("id"): s.get("reason") for s in doc["skipped"]}
    for rid in REQUIRED:
        if rid not in ids:
            problems.append(f"result '{rid}' missing")
    for rid in OPTIONAL:
        if (rid in ids) == (rid in skipped):
            problems.append(f"'{rid}' must be either a result or skipped with a reason")
    for rid, reason in skipped.items():
        if not isinstance(reason, str) or not reason:
            problems.append(f"skipped '{rid}' has no reason")

    for r in doc["results"]:
        rid = r.get("id")
        where = f"result '{rid}'"
        if rid not in REQUIRED and rid not in OPTIONAL:
            problems.append(f"{where}: unknown id")
            continue
        for key in ("name", "unit"):
            if not isinstance(r.get(key), str) or not r[key]:
                problems.append(f"{where}: {key} missing")
        if r.get("unit") not in ("us", "ms"):
            problems.append(f"{where}: unit {r.get('unit')!r} is not us or ms")
        if not isinstance(r.get("n"), int) or r["n"] < 1:
            problems.append(f"{where}: n {r.get('n')!r}")
        for key in ("median", "p99", "mean", "ratio"):
            if not positive(r.get(key)):
                problems.append(f"{where}: {key} {r.get(key)!r} is not a positive number")
        if positive(r.get("median")) and positive(r.get("p99")) and r["p99"] < r["median"]:
            problems.append(f"{where}: p99 below the median")
        b = r.get("baseline")
        if not isinstance(b, dict):
            problems.append(f"{where}: baseline missing")
        else:
            if not isinstance(b.get("name"), str) or not b["name"]:
                problems.append(f"{where}: baseline name missing")
            for key in ("median", "p99"):
                if not positive(b.get(key)):
                    problems.append(f"{where}: baseline {key} {b.get(key)!r}")
            if not isinstance(b.get("n"), int) or b["n"] < 1:
                problems.append(f"{where}: baseline n {b.get('n')!r}")
        want_rate = REQUIRED.get(rid, OPTIONAL.get(rid))
        rate = r.get("rate")
        if want_rate is None:
            if rate is not None:
                problems.append(f"{where}: unexpected rate")
        elif not isinstance(rate, dict) or rate.get("unit") != want_rate:
            problems.append(f"{where}: rate in {want_rate} missing")
        else:
            for key in ("median", "p99", "baseline_median"):
                if not positive(rate.get(key)):
                    problems.append(f"{where}: rate {key} {rate.get(key)!r}")
        if not isinstance(r.get("checks"), dict):
            problems.append(f"{where}: checks missing")

    # Correctness checks that ride along with the timings.
    by_id = {r.get("id"): r for r in doc["results"]}
    qp = by_id.get("qp_solve", {}).get("checks", {})
    if qp.get("solver_failures") != 0 or qp.get("baseline_failures") != 0:
        problems.append(f"qp_solve: failures {qp.get('solver_failures')!r} / {qp.get('baseline_failures')!r}")
    if not isinstance(qp.get("max_abs_dx_solver_vs_baseline"), (int, float)) or qp["max_abs_dx_solver_vs_baseline"] > 1e-6:
        problems.append(f"qp_solve: solver and baseline disagree ({qp.get('max_abs_dx_solver_vs_baseline')!r})")
    if not isinstance(qp.get("recorded_vs_controller_max_dtau_Nm"), (int, float)) or qp["recorded_vs_controller_max_dtau_Nm"] > 1e-6:
        problems.append("qp_solve: the recorded QPs are not the controller's")
    rec = by_id.get("reconstruction_frame", {}).get("checks", {})
    if rec.get("pixels_inserted") != rec.get("pixels_inserted_baseline"):
        problems.append("reconstruction: addFrame and addFrameNaive inserted different pixel counts")
    sc = by_id.get("scan", {}).get("checks", {})
    if sc.get("aborted") is not False or not positive(sc.get("simulated_s")):
        problems.append(f"scan: aborted {sc.get('aborted')!r}, simulated {sc.get('simulated_s')!r} s")
    return problems


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    p = subprocess.run([sys.argv[1], "bench", "--quick", "--json"], capture_output=True, text=True,
                       stdin=subprocess.DEVNULL, timeout=240)
    if p.returncode != 0:
        print(f"sonospine bench exited with {p.returncode}:\n{p.stdout}\n{p.stderr}")
        return 1
    try:
        doc = json.loads(p.stdout)  # stdout is the JSON alone; progress goes to stderr
    except json.JSONDecodeError as e:
        print(f"stdout is not JSON ({e}):\n{p.stdout[:2000]}")
        return 1
    problems = check(doc)
    # Bad usage: exit code 2.
    bad = subprocess.run([sys.argv[1], "bench", "--no-such-flag"], capture_output=True, text=True, stdin=subprocess.DEVNULL)
    if bad.returncode != 2:
        problems.append(f"'bench --no-such-flag' exited with {bad.returncode}, want 2")
    if problems:
        print("sonospine bench --quick --json: FAILED")
        for pr in problems:
            print("  " + pr)
        return 1
    print(f"sonospine bench --quick --json: {len(doc['results'])} results, {len(doc['skipped'])} skipped, "
          f"{doc['wall_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
