// The scan report: tables and plots drawn from the JSON that `sonospine scan`
// embeds in <script id="scan-data"> (schema: docs/report.md). Everything the
// page needs is in the one file; it loads nothing.
//
// When every plot has drawn (and the coronal image decoded), <html> gets
// data-report-state="rendered" and data-plots-rendered="N", and the console
// gets "sonospine-report: rendered N of N plots". Script errors are counted in
// data-report-errors and shown at the top of the page.
import uPlot from "uplot";

const root = document.documentElement;
let errorCount = 0;

function reportError(message) {
  errorCount += 1;
  root.dataset.reportErrors = String(errorCount);
  const box = document.getElementById("errors");
  if (box) {
    box.hidden = false;
    const p = document.createElement("p");
    p.textContent = message;
    box.appendChild(p);
  }
  console.error("sonospine-report: " + message);
}

window.addEventListener("error", (e) => reportError(String(e.message || e)));
window.addEventListener("unhandledrejection", (e) => reportError("unhandled rejection: " + String(e.reason)));
// The page must load nothing: its Content-Security-Policy blocks every fetch, and a blocked one counts as an error.
document.addEventListener("securitypolicyviolation", (e) => reportError(`blocked load of ${e.blockedURI} (${e.violatedDirective})`));

const PHASE_COLOURS = {
  approach: "rgba(120, 144, 156, 0.10)",
  tare: "rgba(255, 193, 7, 0.16)",
  descend: "rgba(3, 169, 244, 0.13)",
  settle: "rgba(156, 39, 176, 0.11)",
  sweep: "rgba(76, 175, 80, 0.09)",
  release: "rgba(255, 87, 34, 0.12)",
  retract: "rgba(96, 125, 139, 0.16)",
};
const COLOURS = {
  actual: "#1565c0",
  reference: "#111111",
  sensor: "#ef6c00",
  band: "rgba(76, 175, 80, 0.22)",
  second: "#c62828",
  third: "#2e7d32",
  event: "#d50000",
};

function el(tag, attrs = {}, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

function get(obj, path) {
  let v = obj;
  for (const k of path.split(".")) {
    if (v === null || v === undefined) return undefined;
    v = v[k];
  }
  return v;
}

function fmt(v, digits = 2, unit = "") {
  if (v === null || v === undefined || (typeof v === "number" && !Number.isFinite(v))) return "n/a";
  if (typeof v === "boolean") return v ? "yes" : "no";
  if (typeof v === "number") {
    const s = Number.isInteger(v) && digits === 0 ? String(v) : v.toFixed(digits);
    return unit ? s + " " + unit : s;
  }
  return String(v);
}

function fillTable(table, rows) {
  for (const [label, value] of rows) {
    const tr = el("tr");
    tr.appendChild(el("th", {}, label));
    tr.appendChild(el("td", {}, value));
    table.appendChild(tr);
  }
}

// ---- plots ------------------------------------------------------------------

/// Shades the phases under the grid and marks the safety events on top.
function timelinePlugin(phases, events) {
  return {
    hooks: {
      drawClear: (u) => {
        const { ctx, bbox } = u;
        ctx.save();
        for (const ph of phases) {
          const x0 = u.valToPos(ph.t0_s, "x", true);
          const x1 = u.valToPos(ph.t1_s, "x", true);
          const l = Math.max(bbox.left, Math.min(x0, x1));
          const r = Math.min(bbox.left + bbox.width, Math.max(x0, x1));
          if (r <= l) continue;
          ctx.fillStyle = PHASE_COLOURS[ph.name] || "rgba(0,0,0,0.05)";
          ctx.fillRect(l, bbox.top, r - l, bbox.height);
        }
        ctx.restore();
      },
      draw: (u) => {
        if (!events.length) return;
        const { ctx, bbox } = u;
        ctx.save();
        ctx.strokeStyle = COLOURS.event;
        ctx.fillStyle = COLOURS.event;
        ctx.lineWidth = 1.5 * devicePixelRatio;
        ctx.setLineDash([6 * devicePixelRatio, 4 * devicePixelRatio]);
        ctx.font = `${11 * devicePixelRatio}px sans-serif`;
        ctx.textBaseline = "top";
        events.forEach((ev, i) => {
          const x = u.valToPos(ev.t_s, "x", true);
          if (x < bbox.left || x > bbox.left + bbox.width) return;
          ctx.beginPath();
          ctx.moveTo(x, bbox.top);
          ctx.lineTo(x, bbox.top + bbox.height);
          ctx.stroke();
          ctx.fillText(`\u26a0 ${i + 1}`, x + 3 * devicePixelRatio, bbox.top + 2 * devicePixelRatio);
        });
        ctx.restore();
      },
    },
  };
}

let plotsExpected = 0;
let plotsDrawn = 0;
let imagePending = false;
let built = false;  // every plot created (uPlot may draw inside its constructor)

function checkDone() {
  if (!built || plotsDrawn < plotsExpected || imagePending) return;
  if (root.dataset.reportState === "rendered") return;
  root.dataset.plotsRendered = String(plotsDrawn);
  root.dataset.reportState = "rendered";
  root.dataset.pageHeight = String(Math.ceil(document.documentElement.scrollHeight));
  console.log(`sonospine-report: rendered ${plotsDrawn} of ${plotsExpected} plots`);
}

/// Width of a plot: the content box of its card.
function plotWidth(card) {
  const cs = getComputedStyle(card);
  const pad = parseFloat(cs.paddingLeft) + parseFloat(cs.paddingRight);
  return Math.max(280, Math.floor(card.clientWidth - pad));
}

const plots = [];

/// One time plot: series = [{label, values, colour, dash, scale, width}], axes = {y: label, y2: label}.
function timePlot(container, spec, t, phases, events) {
  plotsExpected += 1;
  const card = el("div", { class: "card plot", id: "plot-" + spec.id });
  card.appendChild(el("h3", {}, spec.title));
  if (spec.caption) card.appendChild(el("p", { class: "caption" }, spec.caption));
  const target = el("div");
  card.appendChild(target);
  container.appendChild(card);

  const finite = spec.series.reduce((n, s) => n + s.values.filter((v) => v !== null && Number.isFinite(v)).length, 0);
  card.dataset.points = String(finite);
  if (finite === 0) card.appendChild(el("p", { class: "caption empty" }, "no data in this scan"));

  const scales = { x: { time: false } };
  const axes = [{ label: "time (s)", labelSize: 18 }, { scale: "y", label: spec.y, labelSize: 18, size: 56 }];
  if (spec.y2) {
    scales.y2 = spec.y2range ? { range: spec.y2range } : {};
    axes.push({ scale: "y2", side: 1, label: spec.y2, labelSize: 18, size: 56, grid: { show: false } });
  }
  if (spec.yrange) scales.y = { range: spec.yrange };
  const series = [{ label: "t (s)", value: (u, v) => (v === null ? "-" : v.toFixed(2)) }];
  for (const s of spec.series) {
    series.push({
      label: s.label,
      scale: s.scale || "y",
      stroke: s.colour,
      width: s.width || 1.5,
      dash: s.dash,
      spanGaps: false,
      points: { show: false },
      value: (u, v) => (v === null || v === undefined ? "-" : v.toFixed(s.digits ?? 2)),
    });
  }
  const opts = {
    width: plotWidth(card),
    height: spec.height || 240,
    scales,
    axes,
    series,
    bands: spec.bands || [],
    cursor: { sync: { key: "scan-time", setSeries: false }, drag: { x: true, y: false } },
    legend: { live: true },
    plugins: [timelinePlugin(phases, events)],
    hooks: {
      draw: [
        (u) => {
          if (u._sonospineDrawn) return;
          u._sonospineDrawn = true;
          plotsDrawn += 1;
          checkDone();
        },
      ],
    },
  };
  const data = [t, ...spec.series.map((s) => s.values)];
  const u = new uPlot(opts, data, target);
  plots.push({ u, card });
  return u;
}

function map(values, f) {
  return values.map((v) => (v === null || v === undefined ? null : f(v)));
}

function buildPlots(d) {
  const s = d.series;
  const t = s.t;
  const phases = d.phases || [];
  const events = get(d, "summary.safety.events") || [];
  const container = document.getElementById("plots");

  // Phase legend.
  const legend = document.getElementById("phase-legend");
  const seen = new Set();
  for (const ph of phases) {
    if (seen.has(ph.name)) continue;
    seen.add(ph.name);
    const item = el("span", { class: "phase" });
    const sw = el("i");
    sw.style.background = (PHASE_COLOURS[ph.name] || "rgba(0,0,0,0.05)").replace(/[\d.]+\)$/, "0.45)");
    item.appendChild(sw);
    item.appendChild(document.createTextNode(ph.name));
    legend.appendChild(item);
  }
  if (events.length) {
    const item = el("span", { class: "phase" });
    const sw = el("i", { class: "event" });
    item.appendChild(sw);
    item.appendChild(document.createTextNode("safety event"));
    legend.appendChild(item);
  }

  const up = map(s.force_ref_N, (v) => v + 1.0);
  const lo = map(s.force_ref_N, (v) => v - 1.0);
  timePlot(
    container,
    {
      id: "force",
      title: "Contact force",
      caption: "True contact force of the twin, the low-pass filtered F/T sensor reading and the estimate from the joint torques (the supervisor's fast channel) against the reference, with the \u00b11 N band.",
      y: "force (N)",
      height: 280,
      series: [
        { label: "reference + 1 N", values: up, colour: "rgba(76, 175, 80, 0.6)", width: 1 },
        { label: "reference \u2212 1 N", values: lo, colour: "rgba(76, 175, 80, 0.6)", width: 1 },
        { label: "reference", values: s.force_ref_N, colour: COLOURS.reference, dash: [6, 4] },
        { label: "true", values: s.force_true_N, colour: COLOURS.actual },
        { label: "sensor (filtered)", values: s.force_sensor_N, colour: COLOURS.sensor, width: 1.2 },
        { label: "from the joint torques", values: s.force_estimate_N, colour: COLOURS.second, width: 1 },
      ],
      bands: [{ series: [1, 2], fill: COLOURS.band }],
    },
    t,
    phases,
    events,
  );

  const axesNames = [
    ["x", "Lateral position x", "lateral x (mm)"],
    ["y", "Sweep position y", "sweep y (mm)"],
    ["z", "Depth z", "depth z (mm)"],
  ];
  for (const [k, title, y] of axesNames) {
    timePlot(
      container,
      {
        id: "position-" + k,
        title,
        caption: "Probe face centre (frame E) and its reference in the robot base frame.",
        y,
        series: [
          { label: "reference", values: s[k + "_ref_mm"], colour: COLOURS.reference, dash: [6, 4] },
          { label: "probe", values: s[k + "_mm"], colour: COLOURS.actual },
        ],
      },
      t,
      phases,
      events,
    );
  }
  const angleNames = [
    ["ax", "Orientation about x\u2091 (sagittal tilt)", "angle (deg)"],
    ["ay", "Orientation about y\u2091 (lateral tilt)", "angle (deg)"],
    ["az", "Orientation about z\u2091 (axial turn)", "angle (deg)"],
  ];
  for (const [k, title, y] of angleNames) {
    timePlot(
      container,
      {
        id: "orientation-" + k,
        title,
        caption: "Rotation of the probe from the probe-down pose, as rotation-vector components in degrees.",
        y,
        series: [
          { label: "reference", values: s[k + "_ref_deg"], colour: COLOURS.reference, dash: [6, 4] },
          { label: "probe", values: s[k + "_deg"], colour: COLOURS.actual },
        ],
      },
      t,
      phases,
      events,
    );
  }

  timePlot(
    container,
    {
      id: "gains",
      title: "Impedance gains",
      caption: "Stiffness of the outer loop along the sweep (lateral x\u2091, sweep y\u2091, rotation), from the impedance schedule.",
      y: "kp (1/s\u00b2)",
      series: [
        { label: "kp_x", values: s.kp_x, colour: COLOURS.actual, digits: 1 },
        { label: "kp_y", values: s.kp_y, colour: COLOURS.sensor, digits: 1 },
        { label: "kp_rot", values: s.kp_rot, colour: COLOURS.third, digits: 1 },
      ],
    },
    t,
    phases,
    events,
  );

  timePlot(
    container,
    {
      id: "spinous",
      title: "Spinous process in the image",
      caption: "Lateral offset of the detected spinous process from the image centre, and the detector's confidence.",
      y: "offset (mm)",
      y2: "confidence",
      y2range: [0, 1],
      series: [
        { label: "offset", values: s.lateral_offset_mm, colour: COLOURS.actual },
        { label: "confidence", values: s.confidence, colour: COLOURS.sensor, scale: "y2", width: 1 },
      ],
    },
    t,
    phases,
    events,
  );

  timePlot(
    container,
    {
      id: "errors",
      title: "Tracking errors against the ground truth",
      caption: "Probe centre against the true spinous-process line, and the probe axis against the true skin normal.",
      y: "lateral error (mm)",
      y2: "orientation error (deg)",
      series: [
        { label: "lateral error", values: s.lateral_error_mm, colour: COLOURS.actual },
        { label: "orientation error", values: s.orientation_error_deg, colour: COLOURS.second, scale: "y2" },
      ],
    },
    t,
    phases,
    events,
  );

  window.addEventListener("resize", () => {
    for (const p of plots) p.u.setSize({ width: plotWidth(p.card), height: p.u.height });
  });
}

// ---- tables -----------------------------------------------------------------

function buildTables(d) {
  const sm = d.summary || {};
  const st = sm.settings || {};
  const w = st.weights || [];
  const aborted = get(sm, "safety.aborted");
  document.getElementById("title").textContent = `Scan report: ${sm.subject ?? "unknown subject"}`;
  document.title = `sonospine scan report: ${sm.subject ?? ""}`;
  const sub = document.getElementById("subtitle");
  sub.textContent = `${st.mode ?? "?"} mode, ${fmt(st.force_N, 1, "N")}, sweep ${fmt(
    (get(sm, "sweep.length_m") ?? NaN) * 1000,
    0,
    "mm",
  )} in ${fmt(get(sm, "sweep.duration_s"), 1, "s")} \u2014 `;
  const badge = el("span", { class: aborted ? "badge bad" : "badge good" }, aborted ? "aborted" : "completed");
  sub.appendChild(badge);

  fillTable(document.getElementById("settings"), [
    ["subject", sm.subject ?? "n/a"],
    ["actuation mode", st.mode ?? "n/a"],
    ["force reference", fmt(st.force_N, 1, "N")],
    ["task weights (posture, position, orientation, force)", w.length ? w.join(", ") : "n/a"],
    ["impedance", st.impedance ?? "n/a"],
    ["seed", fmt(st.seed, 0)],
    ["detector", get(sm, "imaging.detector") ?? "none"],
    ["sweep length", fmt((get(sm, "sweep.length_m") ?? NaN) * 1000, 1, "mm")],
    ["sweep duration", fmt(get(sm, "sweep.duration_s"), 1, "s")],
    ["simulated time", fmt(get(sm, "timing.simulated_s"), 1, "s")],
    ["ultrasound frames", fmt(sm.frames, 0)],
  ]);
  fillTable(document.getElementById("figures"), [
    ["force error rms / max (true)", `${fmt(get(sm, "force.rms_error_N"), 3)} / ${fmt(get(sm, "force.max_abs_error_N"), 3)} N`],
    ["force error rms / max (sensor)", `${fmt(get(sm, "force_sensor.rms_error_N"), 3)} / ${fmt(get(sm, "force_sensor.max_abs_error_N"), 3)} N`],
    ["peak force (true / sensor)", `${fmt(get(sm, "force.max_N"), 2)} / ${fmt(get(sm, "force_sensor.max_N"), 2)} N`],
    ["lateral error rms", fmt(get(sm, "pose.lateral_rms_mm"), 2, "mm")],
    ["orientation error rms", fmt(get(sm, "pose.orientation_rms_deg"), 2, "deg")],
    ["centering offset rms", fmt(get(sm, "centering.offset_rms_mm"), 2, "mm")],
    ["frames with a detection", fmt((get(sm, "centering.detected_fraction") ?? NaN) * 100, 1, "%")],
    ["spinous-process angle (SPA)", fmt(get(sm, "curvature.spinous_process_angle_deg"), 1, "deg")],
    ["Cobb angle estimated", fmt(get(sm, "curvature.estimated_deg"), 1, "deg")],
    ["Cobb angle true (twin)", fmt(get(sm, "curvature.true_deg"), 1, "deg")],
    // Further curvature figures the scan reports (e.g. a Cobb estimate), as they come.
    ...Object.entries(sm.curvature || {})
      .filter(([k, v]) => typeof v === "number" && !["estimated_deg", "true_deg", "spinous_process_angle_deg"].includes(k))
      .map(([k, v]) => [`curvature ${k.replace(/_deg$/, "").replace(/_/g, " ")}`, fmt(v, 1, k.endsWith("_deg") ? "deg" : "")]),
    ["real-time factor", fmt(get(sm, "timing.real_time_factor"), 2)],
    ["control step median", fmt(get(sm, "timing.control_step_us_median"), 1, "\u00b5s")],
    ["QP solve median / p99", `${fmt(get(sm, "timing.qp_us_median"), 1)} / ${fmt(get(sm, "timing.qp_us_p99"), 1)} \u00b5s`],
    ["QP failures", fmt(get(sm, "safety.qp_failures"), 0)],
    ["aborted", fmt(aborted)],
  ]);
  const ev = document.getElementById("events");
  const events = get(sm, "safety.events") || [];
  if (!events.length) {
    ev.appendChild(el("tr", {}, "")).appendChild(el("td", { class: "none" }, "none"));
  } else {
    const head = el("tr");
    for (const h of ["#", "time (s)", "cause", "action"]) head.appendChild(el("th", {}, h));
    ev.appendChild(head);
    events.forEach((e, i) => {
      const tr = el("tr");
      tr.appendChild(el("td", {}, `\u26a0 ${i + 1}`));
      tr.appendChild(el("td", {}, fmt(e.t_s, 2)));
      tr.appendChild(el("td", {}, e.cause ?? ""));
      tr.appendChild(el("td", {}, e.action ?? ""));
      ev.appendChild(tr);
    });
  }
  const dec = d.decimation || {};
  document.getElementById("footer").textContent =
    `Plotted ${dec.plotted_rows ?? "?"} of the ${dec.log_rows ?? "?"} rows of log.csv` +
    (dec.stride > 1 ? ` (one in ${dec.stride}, and the first row of each phase). ` : ". ") +
    "Drag across a plot to zoom, double-click to reset.";
}

function buildCoronal(d) {
  const fig = document.getElementById("coronal");
  const sm = d.summary || {};
  const est = get(sm, "curvature.estimated_deg");
  const truth = get(sm, "curvature.true_deg");
  const note = get(sm, "curvature.note");
  const c = d.coronal;
  if (!c || !c.png_base64) {
    fig.appendChild(el("p", { class: "none" }, "no coronal image (the scan recorded no ultrasound frames)"));
  } else {
    const img = el("img", { alt: "coronal projection of the reconstructed volume", id: "coronal-image" });
    imagePending = true;
    img.addEventListener("load", () => {
      imagePending = false;
      root.dataset.coronalImage = `${img.naturalWidth}x${img.naturalHeight}`;
      checkDone();
    });
    img.addEventListener("error", () => {
      imagePending = false;
      reportError("the coronal image cannot be decoded");
      checkDone();
    });
    img.src = "data:image/png;base64," + c.png_base64;
    fig.appendChild(img);
  }
  const spa = get(sm, "curvature.spinous_process_angle_deg");
  let caption = `Spinous-process angle ${fmt(spa, 1, "deg")}; Cobb angle estimated ${fmt(est, 1, "deg")}, ` +
    `true ${fmt(truth, 1, "deg")}.`;
  if (note) caption += ` (${note})`;
  const cap = el("figcaption", { id: "coronal-angle" }, caption);
  fig.appendChild(cap);
}

function main() {
  const node = document.getElementById("scan-data");
  let data;
  try {
    data = JSON.parse(node.textContent);
  } catch (e) {
    reportError("this page holds no scan data (it is the report template; sonospine scan fills it in)");
    return;
  }
  if (!data || data.format !== "sonospine-report/1" || !data.series || !Array.isArray(data.series.t)) {
    reportError("unknown scan data format");
    return;
  }
  buildTables(data);
  buildCoronal(data);
  buildPlots(data);
  root.dataset.plotsExpected = String(plotsExpected);
  built = true;
  checkDone();
}

main();
