#!/usr/bin/env python3
"""Crash safety of a scan (DESIGN.md section 9, docs/safety.md "Crash safety").

Starts `sonospine scan` (short sweep, with images) as a child process, waits
until its scan.seq.mha holds frames from the sweep, kill -9's it mid-sweep and
checks that `sonospine reconstruct` works on the surviving file: every frame
the header counted just before the kill is still there and complete (at most
the frame being written when the kill landed is lost), nothing is truncated,
and the volume has data.

Usage: check_crash_safety.py SONOSPINE_BINARY WORK_DIR
"""
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

MIN_FRAMES = 8          # wait for this many frames (0.8 s of sweep at 10 fps) ...
EXTRA_WAIT_S = 0.5      # ... then a little longer, so the kill lands mid-sweep
TIMEOUT_S = 240.0


def frame_count(path):
    """DimSize's third value as the header says now (None if not readable yet)."""
    try:
        with open(path, "rb") as f:
            head = f.read(8192).decode("latin-1")
    except OSError:
        return None
    m = re.search(r"^DimSize = (\d+) (\d+) +(\d+)", head, re.M)
    return int(m.group(3)) if m else None


def fail(msg):
    print("FAIL: " + msg)
    sys.exit(1)


def main():
    binary, work = sys.argv[1], sys.argv[2]
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    out = os.path.join(work, "scan")
    seq = os.path.join(out, "scan.seq.mha")
    # A sweep far longer than the test waits: the kill always lands mid-sweep.
    cmd = [binary, "scan", "--subject", "phantom", "--sweep-seconds", "60", "--detector", "classical", "--out", out]
    log = open(os.path.join(work, "scan.log"), "wb")
    child = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    t0 = time.monotonic()
    n = None
    while True:
        if child.poll() is not None:
            fail("the scan ended (rc %d) before the kill; see %s" % (child.returncode, log.name))
        if time.monotonic() - t0 > TIMEOUT_S:
            child.kill()
            fail("no %d frames within %.0f s" % (MIN_FRAMES, TIMEOUT_S))
        n = frame_count(seq)
        if n is not None and n >= MIN_FRAMES:
            break
        time.sleep(0.05)
    time.sleep(EXTRA_WAIT_S)
    counted = frame_count(seq)  # frames the writer had completed just before the kill
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    log.close()
    if child.returncode != -signal.SIGKILL:
        fail("the scan was not killed by SIGKILL (rc %s)" % child.returncode)
    if os.path.exists(os.path.join(out, "summary.json")):
        fail("summary.json exists: the scan had finished, the kill did not land mid-scan")
    after = frame_count(seq)
    print("frames counted before the kill: %d, in the file after it: %d" % (counted, after))
    if after is None or after < counted:
        fail("frames were lost: %s < %d" % (after, counted))

    # log.csv is streamed (flushed every second): the sweep rows up to about a
    # second before the kill are there (10 log rows per frame period).
    with open(os.path.join(out, "log.csv")) as f:
        sweep_rows = sum(1 for line in f if ",sweep," in line)
    print("log.csv after the kill: %d sweep rows (frames counted %d)" % (sweep_rows, counted))
    if sweep_rows < (counted - 12) * 10:
        fail("log.csv lost more than about a second: %d sweep rows for %d frames" % (sweep_rows, counted))

    vol = os.path.join(work, "volume.nrrd")
    r = subprocess.run([binary, "reconstruct", seq, "--out", vol], capture_output=True, text=True)
    if r.returncode != 0:
        fail("sonospine reconstruct failed on the surviving file (rc %d): %s" % (r.returncode, r.stderr))
    rep = json.loads(r.stdout)
    fr = rep["frames"]
    print("reconstruct: frames declared %d, complete %d, used %d, truncated %s; voxels %d, empty %d"
          % (fr["declared"], fr["complete"], fr["used"], fr["truncated"], rep["volume"]["voxels"],
             rep["volume"]["empty_voxels"]))
    if fr["declared"] != after:
        fail("reconstruct read %d declared frames, the header says %d" % (fr["declared"], after))
    if fr["complete"] != fr["declared"] or fr["truncated"]:
        fail("a counted frame is incomplete: %d of %d complete, truncated %s"
             % (fr["complete"], fr["declared"], fr["truncated"]))
    if fr["used"] < counted:
        fail("only %d frames used, %d were written before the kill" % (fr["used"], counted))
    if not os.path.getsize(vol) or rep["volume"]["empty_voxels"] >= rep["volume"]["voxels"]:
        fail("the volume is empty")
    print("OK")


if __name__ == "__main__":
    main()
