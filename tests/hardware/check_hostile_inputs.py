#!/usr/bin/env python3
"""Runs the hostile inputs of hostile_inputs.py through sonospine scan --cloud,
--camera-pose and the emulator programs: each must exit 1 (a bad file or value:
one printable "error: " line) or 2 (a bad option: CLI11's message), never a
signal, with the expected message.
Usage: check_hostile_inputs.py SONOSPINE XARM_EMULATOR FT300_EMULATOR WORKDIR"""
import os
import re
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import hostile_inputs as hi

def run(cmd):
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=60)
    return p.returncode, p.stderr.decode("utf-8", "replace")

def check(what, cmd, codes, pattern, failures):
    rc, err = run(cmd)
    lines = [l for l in err.splitlines() if l.strip()]
    problems = []
    if rc < 0:
        problems.append("killed by signal %d" % -rc)
    elif rc not in codes:
        problems.append("exit %d, expected %s" % (rc, " or ".join(map(str, codes))))
    if not re.search(pattern, err):
        problems.append("message does not match /%s/" % pattern)
    if any(not l.isprintable() for l in lines):
        problems.append("unprintable characters in the message")
    errors = [l for l in lines if l.startswith("error: ")]
    if codes == (1,) and len(errors) != 1:
        problems.append("%d error lines, expected 1" % len(errors))
    if codes == (2,) and (not lines or len(lines) > 2):
        problems.append("%d lines, expected the message (and CLI11's hint)" % len(lines))
    status = "ok" if not problems else "FAILED: " + "; ".join(problems)
    print("%-34s exit %3d  %s" % (what, rc, status))
    if problems:
        print("  stderr: " + err.strip().replace("\n", "\n          "))
        failures.append(what)

def main():
    sonospine, xarm, ft300, work = sys.argv[1:5]
    os.makedirs(work, exist_ok=True)
    failures = []
    for name, data, pattern in hi.CLOUDS:
        path = os.path.join(work, name)
        with open(path, "wb") as f:
            f.write(data)
        check(name, [sonospine, "scan", "--cloud", path, "--camera-pose", hi.POSE, "--no-images",
                     "--out", os.path.join(work, "out")], (1,), re.escape(path) + ": .*" + pattern, failures)
    good = os.path.join(work, "good.pcd")
    with open(good, "wb") as f:
        f.write(hi.pcd_header() + b"0.01 0.02 0.6\n")
    for pose, pattern in hi.POSES:
        check("--camera-pose " + pose[:24], [sonospine, "scan", "--cloud", good, "--camera-pose", pose, "--no-images",
                                             "--out", os.path.join(work, "out")], (1,), pattern, failures)
    programs = {"xarm": xarm, "ft300": ft300}
    for prog, args, pattern in hi.EMULATOR_ARGS:
        check(prog + " " + " ".join(args), [programs[prog]] + args, (2,), pattern, failures)
    if failures:
        print("%d of the hostile inputs were not refused as expected" % len(failures))
        return 1
    return 0

if __name__ == "__main__":
    sys.exit(main())
