#!/usr/bin/env python3
"""sonospine trial end to end on short scans (docs/trials.md).

1. Bad manifests exit 2 with one error line naming the manifest and the key,
   before any run starts.
2. A trial of three short scans killed (SIGKILL) after its first run resumes
   when started again: the finished run is kept, the others run.
3. trial.json's per-run figures equal each run's summary.json, and its
   aggregates equal those computed here from the summaries.
4. SIGTERM stops the running scans (none is left behind), writes the trial
   files with the unfinished runs pending and exits 130.
5. --backend slurm --dry-run writes an array script bash accepts and the run
   list, and runs nothing.

Usage: check_trial_cli.py SONOSPINE_BINARY WORK_DIR
"""
import csv
import json
import math
import os
import shutil
import signal
import statistics
import subprocess
import sys
import time

TIMEOUT_S = 400.0


def fail(msg):
    print("FAIL: " + msg)
    sys.exit(1)


def run(binary, args, **kw):
    return subprocess.run([binary] + args, capture_output=True, text=True, timeout=TIMEOUT_S, **kw)


def write(path, text):
    with open(path, "w") as f:
        f.write(text)


def check_bad_manifests(binary, work):
    cases = {
        "unknown-key": ("subjects: [subject-1]\nmodez: [torque]\n", "modez"),
        "no-subjects": ("subjects: []\n", "subjects"),
        "missing-file": ("subjects: [nowhere/patient.yaml]\n", "subjects[0]"),
        "bad-fault": ("subjects: [subject-1]\nfaults: [ft-spike@soon]\n", "faults"),
    }
    for name, (text, key) in cases.items():
        manifest = os.path.join(work, name + ".yaml")
        write(manifest, text)
        out = os.path.join(work, "bad-" + name)
        r = run(binary, ["trial", manifest, "--out", out])
        lines = [l for l in r.stderr.splitlines() if l.strip()]
        if r.returncode != 2:
            fail("%s: exit code %d, expected 2 (stderr: %s)" % (name, r.returncode, r.stderr))
        if len(lines) != 1 or manifest not in lines[0] or (key + ":") not in lines[0]:
            fail("%s: expected one line naming %s and %s, got %r" % (name, manifest, key, r.stderr))
        if os.path.exists(os.path.join(out, "runs")):
            fail("%s: a run folder was created for a bad manifest" % name)
    print("bad manifests: exit 2, one line each")


def wait_for(what, done, child):
    t0 = time.monotonic()
    while not done():
        if child.poll() is not None:
            fail("the trial ended (rc %d) before %s" % (child.returncode, what))
        if time.monotonic() - t0 > TIMEOUT_S:
            child.kill()
            fail("no %s within %.0f s" % (what, TIMEOUT_S))
        time.sleep(0.1)


def number(d, *path):
    for k in path:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d if isinstance(d, (int, float)) and not isinstance(d, bool) and math.isfinite(d) else None


def same(a, b):
    if a is None or b is None:
        return a is None and b is None
    return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12)


def check_trial(binary, work):
    manifest = os.path.join(work, "trial.yaml")
    write(manifest, "subjects: [subject-1, phantom]\nseeds: [1, 2]\n"
                    "scan_args: [--no-images, --sweep-seconds, '3']\n")
    out = os.path.join(work, "trial")
    shutil.rmtree(out, ignore_errors=True)
    args = ["trial", manifest, "--out", out, "--jobs", "1"]
    child = subprocess.Popen([binary] + args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    runs_dir = os.path.join(out, "runs")

    def statuses():
        if not os.path.isdir(runs_dir):
            return []
        return [d for d in sorted(os.listdir(runs_dir)) if os.path.isfile(os.path.join(runs_dir, d, "status.json"))]

    wait_for("first finished run", lambda: len(statuses()) >= 1, child)
    child.kill()
    child.wait()
    first = statuses()
    if len(first) != 1:
        fail("expected one finished run when the trial was killed, found %s" % first)
    kept = os.path.join(runs_dir, first[0], "status.json")
    kept_mtime = os.stat(kept).st_mtime_ns
    time.sleep(0.5)  # a scan stopped by the kill exits on its own

    r = run(binary, args)
    if r.returncode != 0:
        fail("resumed trial: exit code %d\n%s%s" % (r.returncode, r.stdout, r.stderr))
    if "4 runs, 1 finished before, 3 to run" not in r.stdout:
        fail("resumed trial did not keep the finished run:\n" + r.stdout)
    if os.stat(kept).st_mtime_ns != kept_mtime:
        fail("the finished run %s ran again" % first[0])
    print("resume after kill: %s kept, 3 runs ran" % first[0])

    with open(os.path.join(out, "trial.json")) as f:
        trial = json.load(f)
    runs = trial["runs"]
    if len(runs) != 4:
        fail("trial.json has %d runs, expected 4" % len(runs))
    pairs = {"force_rms_error_N": ("force", "rms_error_N"), "force_max_abs_error_N": ("force", "max_abs_error_N"),
             "lateral_rms_mm": ("pose", "lateral_rms_mm"), "orientation_rms_deg": ("pose", "orientation_rms_deg"),
             "centering_offset_rms_mm": ("centering", "offset_rms_mm"), "force_N": ("settings", "force_N"),
             "cobb_estimated_deg": ("curvature", "estimated_deg"), "cobb_true_deg": ("curvature", "true_deg"),
             "secondary_cobb_estimated_deg": ("curvature", "secondary_estimated_deg"),
             "secondary_cobb_true_deg": ("curvature", "secondary_true_deg"),
             "real_time_factor": ("timing", "real_time_factor")}
    force_rms = []
    for run_ in runs:
        with open(os.path.join(out, run_["dir"], "summary.json")) as f:
            summary = json.load(f)
        for key, path in pairs.items():
            if not same(run_[key], number(summary, *path)):
                fail("%s: %s is %r in trial.json, %r in summary.json" % (run_["id"], key, run_[key], number(summary, *path)))
        if run_["aborted"] != summary["safety"]["aborted"] or run_["abort_reason"] != summary["safety"].get("abort_reason"):
            fail("%s: aborted/abort_reason differ from summary.json" % run_["id"])
        if run_["curve_type_estimated"] != summary["curvature"].get("curve_type"):
            fail("%s: curve_type_estimated differs from summary.json" % run_["id"])
        want = "aborted" if summary["safety"]["aborted"] else "completed"
        if run_["status"] != want:
            fail("%s: status %s, summary says %s" % (run_["id"], run_["status"], want))
        if run_["force_rms_error_N"] is not None:
            force_rms.append(run_["force_rms_error_N"])
    agg = trial["aggregate"]
    counts = {s: sum(1 for x in runs if x["status"] == s) for s in ("completed", "aborted", "crashed", "failed", "pending")}
    for s, n in counts.items():
        if agg[s] != n:
            fail("aggregate %s is %r, counted %d" % (s, agg[s], n))
    med = agg["modes"]["torque"]["force_rms_error_N"]
    if not (same(med["median"], statistics.median(force_rms)) and same(med["max"], max(force_rms))):
        fail("aggregate force rms %r, computed median %r max %r" % (med, statistics.median(force_rms), max(force_rms)))
    with open(os.path.join(out, "trial.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    if [r_["id"] for r_ in rows] != [x["id"] for x in runs]:
        fail("trial.csv rows differ from trial.json runs")
    if not os.path.isfile(os.path.join(out, "trial.html")):
        fail("no trial.html")
    print("trial.json equals the summaries of %d runs; aggregates recomputed" % len(runs))
    return manifest


def scans_running(out):
    """sonospine scan processes writing under `out` (from /proc)."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open("/proc/%s/cmdline" % pid, "rb") as f:
                argv = f.read().split(b"\0")
        except OSError:
            continue
        if b"scan" in argv and any(a.startswith(out.encode()) for a in argv):
            found.append(int(pid))
    return found


def check_interrupt(binary, work, manifest):
    out = os.path.join(work, "interrupted")
    shutil.rmtree(out, ignore_errors=True)
    child = subprocess.Popen([binary, "trial", manifest, "--out", out, "--jobs", "2"],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    wait_for("running scans", lambda: len(scans_running(out)) >= 1, child)
    child.send_signal(signal.SIGTERM)
    try:
        text, _ = child.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        child.kill()
        fail("the trial did not stop within 60 s of SIGTERM")
    if child.returncode != 130:
        fail("interrupted trial: exit code %d, expected 130\n%s" % (child.returncode, text))
    left = scans_running(out)
    if left:
        fail("scan processes left running after the trial stopped: %s" % left)
    with open(os.path.join(out, "trial.json")) as f:
        agg = json.load(f)["aggregate"]
    if agg["pending"] < 1 or agg["runs"] != 4:
        fail("interrupted trial: expected pending runs in trial.json, got %r" % agg)
    print("SIGTERM: exit 130, %d runs pending, no scan left running" % agg["pending"])


def check_slurm_dry_run(binary, work, manifest):
    out = os.path.join(work, "slurm-dry")
    shutil.rmtree(out, ignore_errors=True)
    r = run(binary, ["trial", manifest, "--out", out, "--backend", "slurm", "--jobs", "3", "--dry-run"])
    if r.returncode != 0:
        fail("slurm dry run: exit code %d: %s" % (r.returncode, r.stderr))
    script = os.path.join(out, "slurm", "trial.sbatch")
    with open(script) as f:
        text = f.read()
    if "#SBATCH --array=0-3%3\n" not in text:
        fail("no '#SBATCH --array=0-3%3' in " + script)
    if subprocess.run(["bash", "-n", script]).returncode != 0:
        fail(script + " is not valid bash")
    with open(os.path.join(out, "run_list.tsv")) as f:
        rows = list(csv.DictReader(f, delimiter="\t"))
    if len(rows) != 4 or any(not row["command"].split()[1] == "scan" for row in rows):
        fail("run_list.tsv: expected 4 scan commands, got %r" % rows)
    if os.path.isdir(os.path.join(out, "runs")) and os.listdir(os.path.join(out, "runs")):
        fail("the dry run ran something")
    print("slurm dry run: array script and run list, nothing ran")


def main():
    binary, work = sys.argv[1], sys.argv[2]
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    check_bad_manifests(binary, work)
    manifest = check_trial(binary, work)
    check_interrupt(binary, work, manifest)
    check_slurm_dry_run(binary, work, manifest)
    print("PASS")


if __name__ == "__main__":
    main()
