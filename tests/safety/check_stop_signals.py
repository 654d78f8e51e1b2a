#!/usr/bin/env python3
"""Every way a scan can be stopped ends safely and keeps its data (docs/safety.md).

1. SIGTERM and SIGHUP mid-sweep are the operator stop: the scan releases,
   retracts and writes summary.json (aborted, operator_stop, what was swept)
   and log.csv (ending in the retract), and the twin's true force stays
   under the hard limit.
2. SIGINT while the volume is being reconstructed: summary.json and log.csv
   of the finished scan are on disk.

Usage: check_stop_signals.py SONOSPINE_BINARY WORK_DIR
"""
import csv
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

TIMEOUT_S = 240.0


def fail(msg):
    print("FAIL: " + msg)
    sys.exit(1)


def log_phases(path):
    try:
        with open(path, newline="") as f:
            return [row["phase"] for row in csv.DictReader(f)]
    except (OSError, KeyError, csv.Error):
        return []


def wait_until(child, what, done):
    t0 = time.monotonic()
    while not done():
        if child.poll() is not None:
            fail("the scan ended (rc %d) before %s" % (child.returncode, what))
        if time.monotonic() - t0 > TIMEOUT_S:
            child.kill()
            fail("no %s within %.0f s" % (what, TIMEOUT_S))
        time.sleep(0.05)


def stop_mid_sweep(binary, work, sig):
    out = os.path.join(work, "scan-" + sig.name)
    cmd = [binary, "scan", "--subject", "phantom", "--no-images", "--out", out]  # the whole sweep: the signal lands mid-sweep
    console = open(out + ".log", "wb")
    child = subprocess.Popen(cmd, stdout=console, stderr=subprocess.STDOUT)
    # log.csv is streamed: wait for a second of sweep rows in it.
    wait_until(child, "a second of sweep in log.csv", lambda: log_phases(os.path.join(out, "log.csv")).count("sweep") >= 100)
    child.send_signal(sig)
    rc = child.wait(timeout=TIMEOUT_S)
    console.close()
    if rc != 3:
        fail("%s: exit code %d, expected 3 (an aborted scan)" % (sig.name, rc))
    with open(os.path.join(out, "summary.json")) as f:
        s = json.load(f)
    causes = [e["cause"] for e in s["safety"]["events"]]
    if not s["safety"]["aborted"] or not any(c.startswith("operator_stop") for c in causes):
        fail("%s: the summary does not show an operator stop: %s" % (sig.name, causes))
    if s["sweep"]["completed"] or not 0 < s["sweep"]["length_m"] < s["sweep"]["planned_length_m"]:
        fail("%s: the summary's sweep is not what was swept: %s" % (sig.name, s["sweep"]))
    with open(out + ".log", "rb") as f:
        text = f.read().decode("utf-8", "replace")
    # Said where it happened (the progress line) and once more at the end, with what the robot did.
    if not re.search(r"aborted at [0-9.]+ s during the sweep: operator_stop", text) or \
            not re.search(r"scan aborted at [0-9.]+ s: operator_stop: .*; the robot: .*\(exit code 3\)", text):
        fail("%s: the console does not say the scan aborted and why:\n%s" % (sig.name, text[-2000:]))
    phases = log_phases(os.path.join(out, "log.csv"))
    if not phases or phases[-1] != "retract":
        fail("%s: log.csv does not end in the retract: %s" % (sig.name, phases[-3:]))
    force_max = s["safety"]["truth"]["force_max_N"]
    if force_max > s["safety"]["truth"]["force_limit_N"]:
        fail("%s: true force %.1f N above the limit" % (sig.name, force_max))
    print("%s mid-sweep: swept %.0f of %.0f mm, log.csv %d rows ending in the retract, true force max %.1f N"
          % (sig.name, s["sweep"]["length_m"] * 1e3, s["sweep"]["planned_length_m"] * 1e3, len(phases), force_max))


def interrupt_reconstruction(binary, work):
    out = os.path.join(work, "scan-reconstruct")
    cmd = [binary, "scan", "--subject", "phantom", "--sweep-seconds", "3", "--detector", "classical", "--out", out]
    console_path = out + ".log"
    console = open(console_path, "wb")
    child = subprocess.Popen(cmd, stdout=console, stderr=subprocess.STDOUT)

    def reconstructing():
        with open(console_path, "rb") as f:
            return b"reconstructing the volume" in f.read()

    wait_until(child, "the reconstruction", reconstructing)
    child.send_signal(signal.SIGINT)
    child.wait(timeout=TIMEOUT_S)
    console.close()
    for name in ("summary.json", "log.csv"):
        if not os.path.exists(os.path.join(out, name)):
            fail("SIGINT during the reconstruction: %s lost" % name)
    with open(os.path.join(out, "summary.json")) as f:
        s = json.load(f)
    if not s["sweep"]["completed"]:
        fail("SIGINT during the reconstruction: the finished sweep reads as stopped")
    print("SIGINT during the reconstruction: summary.json and log.csv kept (rc %d)" % child.returncode)


def main():
    binary, work = sys.argv[1], sys.argv[2]
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    for sig in (signal.SIGTERM, signal.SIGHUP):
        stop_mid_sweep(binary, work, sig)
    interrupt_reconstruction(binary, work)
    print("OK")


if __name__ == "__main__":
    main()
