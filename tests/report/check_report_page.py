#!/usr/bin/env python3
"""Opens a scan report (DIR/report.html) in headless Chromium and checks it.

Checks: the file is under 5 MB and loads nothing (its CSP would block it);
every plot drew (<html data-report-state="rendered" data-plots-rendered=N>
with N = data-plots-expected = --plots); the coronal image decoded (with
--coronal); the page reported no error (data-report-errors) and logged
nothing to the console but its "rendered" line. Then saves a screenshot of the
whole page (--screenshot) and checks that it is a PNG of that size.

Exit codes: 0 pass, 1 fail, 77 Chromium is not installed (ctest SKIP_RETURN_CODE).

  check_report_page.py REPORT.html [--plots 10] [--coronal] [--screenshot OUT.png] [--width 1400]
  check_report_page.py --scan BIN --out DIR [--scan-args "..."] ...   (runs BIN scan first, checks DIR/report.html)
"""
import argparse
import html.parser
import os
import re
import shutil
import struct
import subprocess
import sys
import tempfile

SKIP = 77
MAX_BYTES = 5 * 1024 * 1024
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
]
RENDERED_LINE = re.compile(r'"sonospine-report: rendered (\d+) of (\d+) plots"')


def find_chromium():
    for name in (os.environ.get("SONOSPINE_CHROMIUM", ""), "chromium", "chromium-browser"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def run_chromium(chromium, url, extra, timeout_s=120):
    """Runs Chromium with a fresh profile; returns (stdout, stderr)."""
    profile = tempfile.mkdtemp(prefix="sonospine-chromium-")
    try:
        cmd = [chromium, *FLAGS, f"--user-data-dir={profile}", "--virtual-time-budget=15000", *extra, url]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, stdin=subprocess.DEVNULL)
        if p.returncode != 0:
            raise RuntimeError(f"chromium exited with {p.returncode}:\n{p.stderr[-3000:]}")
        return p.stdout, p.stderr
    finally:
        shutil.rmtree(profile, ignore_errors=True)


class HtmlAttributes(html.parser.HTMLParser):
    """The attributes of the <html> element and the text of #errors."""

    def __init__(self):
        super().__init__()
        self.html = None
        self.in_errors = 0
        self.errors_text = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "html" and self.html is None:
            self.html = a
        if self.in_errors:
            self.in_errors += 1
        elif a.get("id") == "errors":
            self.in_errors = 1

    def handle_endtag(self, tag):
        if self.in_errors:
            self.in_errors -= 1

    def handle_data(self, data):
        if self.in_errors:
            self.errors_text.append(data)


def png_size(path):
    with open(path, "rb") as f:
        head = f.read(24)
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        raise RuntimeError(f"{path}: not a PNG file")
    return struct.unpack(">II", head[16:24])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report", nargs="?", help="the report (default: DIR/report.html with --scan)")
    ap.add_argument("--scan", metavar="BIN", help="run `BIN scan ... --out DIR` first")
    ap.add_argument("--out", metavar="DIR", help="output folder of the scan")
    ap.add_argument("--scan-args", default="--subject phantom --sweep-seconds 3 --detector classical")
    ap.add_argument("--plots", type=int, default=10, help="plots the page must draw")
    ap.add_argument("--coronal", action="store_true", help="the page must show the coronal image")
    ap.add_argument("--screenshot", help="save a full-page screenshot here")
    ap.add_argument("--width", type=int, default=1400)
    args = ap.parse_args()
    if args.scan and not args.out:
        ap.error("--scan needs --out")
    if not args.scan and not args.report:
        ap.error("give a report or --scan")

    chromium = find_chromium()
    if chromium is None:
        print("chromium is not installed (apt-get install chromium): skipped")
        return SKIP
    if args.scan:
        shutil.rmtree(args.out, ignore_errors=True)
        cmd = [args.scan, "scan", *args.scan_args.split(), "--out", args.out]
        p = subprocess.run(cmd, capture_output=True, text=True, stdin=subprocess.DEVNULL)
        if p.returncode != 0:
            print(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stdout}\n{p.stderr}")
            return 1
        args.report = args.report or os.path.join(args.out, "report.html")

    problems = []
    size = os.path.getsize(args.report)
    if size >= MAX_BYTES:
        problems.append(f"the report is {size} bytes (limit {MAX_BYTES})")
    url = "file://" + os.path.abspath(args.report)
    dom, log = run_chromium(chromium, url, [f"--window-size={args.width},1200", "--enable-logging=stderr", "--v=0",
                                            "--dump-dom"])
    parser = HtmlAttributes()
    parser.feed(dom)
    attrs = parser.html or {}
    state = attrs.get("data-report-state")
    rendered = attrs.get("data-plots-rendered")
    expected = attrs.get("data-plots-expected")
    if state != "rendered":
        problems.append(f"the page did not finish rendering (data-report-state={state!r})")
    if rendered != str(args.plots) or expected != str(args.plots):
        problems.append(f"plots rendered {rendered!r} of {expected!r}, want {args.plots}")
    if attrs.get("data-report-errors"):
        problems.append(f"the page reported {attrs['data-report-errors']} errors: {' '.join(parser.errors_text).strip()}")
    if args.coronal and not re.fullmatch(r"[1-9]\d*x[1-9]\d*", attrs.get("data-coronal-image", "")):
        problems.append("the coronal image is missing or did not decode")
    # Console: exactly the "rendered" line, nothing else (no errors, warnings or uncaught exceptions).
    console = [line for line in log.splitlines() if ":CONSOLE" in line]
    done = [m for m in (RENDERED_LINE.search(line) for line in console) if m]
    if len(done) != 1 or done[0].group(1) != str(args.plots):
        problems.append(f"the console has no 'rendered {args.plots} of {args.plots} plots' line")
    problems += [f"console: {line}" for line in console if not RENDERED_LINE.search(line)]
    if not attrs.get("data-page-height", "").isdigit():
        problems.append("the page did not report its height")

    if args.screenshot and not problems:
        height = min(max(int(attrs["data-page-height"]), 600), 16000)
        out = os.path.abspath(args.screenshot)
        os.makedirs(os.path.dirname(out), exist_ok=True)
        if os.path.exists(out):
            os.remove(out)
        run_chromium(chromium, url, [f"--window-size={args.width},{height}", f"--screenshot={out}"])
        if not os.path.exists(out):
            problems.append("chromium wrote no screenshot")
        else:
            w, h = png_size(out)
            if (w, h) != (args.width, height):
                problems.append(f"the screenshot is {w}x{h}, want {args.width}x{height}")
            elif os.path.getsize(out) < 20000:
                problems.append("the screenshot is nearly empty")
            else:
                print(f"screenshot {out} ({w}x{h})")

    if problems:
        print(f"{args.report}: FAILED")
        for p in problems:
            print("  " + p)
        return 1
    print(f"{args.report}: {args.plots} plots rendered, no errors, {size} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
