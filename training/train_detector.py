#!/usr/bin/python3
"""Trains the spinous-process heatmap network on synth-us folders and exports it
as ONNX with its settings (docs/ultrasound.md, "Training the detector").

Contract of the exported model (DESIGN section 6): input "image" 1x1xHxW float
(the grey frame resized with area interpolation, scaled to 0..1), output
"heatmap" 1x1xhxw in 0..1 covering the whole frame; the detection is the
arg-max and the confidence its peak value.

Usage (normally through training/train_detector.sh):
  train_detector.py --train DIR... --val DIR... --out models/detector/spinous_heatmap.onnx
"""
import argparse
import csv
import json
import math
import os
import random
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from PIL import Image

FULL_W, FULL_H = 640, 480


def load_folder(path):
    """Images (uint8, N x H x W) and labels (visible, u, v in 640x480 pixels) of a synth-us folder."""
    with open(os.path.join(path, "synth.json")) as f:
        meta = json.load(f)
    images, labels = [], []
    with open(os.path.join(path, "labels.csv")) as f:
        for row in csv.DictReader(f):
            img = np.asarray(Image.open(os.path.join(path, row["image"])).convert("L"), dtype=np.uint8)
            images.append(img)
            vis = row["visible"] == "1"
            labels.append((1.0 if vis else 0.0, float(row["u"]) if vis else 0.0, float(row["v"]) if vis else 0.0))
    return np.stack(images), np.asarray(labels, dtype=np.float32), meta


def conv(cin, cout, stride=1, dilation=1):
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class HeatmapNet(nn.Module):
    """Small encoder-decoder: stride 8 encoder with a dilated context layer,
    two nearest-neighbour upsampling steps with skip connections, heatmap at
    stride 2 of the input."""

    def __init__(self, c=(8, 16, 24, 32)):
        super().__init__()
        c1, c2, c3, c4 = c
        self.e1 = conv(1, c1)                                               # H x W
        self.e2 = conv(c1, c2, 2)                                           # H/2
        self.e3 = nn.Sequential(conv(c2, c3, 2), conv(c3, c3))              # H/4
        self.e4 = nn.Sequential(conv(c3, c4, 2), conv(c4, c4, dilation=2))  # H/8
        self.r4 = nn.Conv2d(c4, 16, 1)
        self.d3 = conv(16 + c3, 16)
        self.r3 = nn.Conv2d(16, 8, 1)
        self.d2 = conv(8 + c2, 8)
        self.head = nn.Conv2d(8, 1, 1)

    def forward(self, x):
        x1 = self.e1(x)
        x2 = self.e2(x1)
        x3 = self.e3(x2)
        x4 = self.e4(x3)
        y = F.interpolate(self.r4(x4), scale_factor=2, mode="nearest")
        y = self.d3(torch.cat([y, x3], 1))
        y = F.interpolate(self.r3(y), scale_factor=2, mode="nearest")
        y = self.d2(torch.cat([y, x2], 1))
        return self.head(y)  # logits


class Exported(nn.Module):
    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, x):
        return torch.sigmoid(self.net(x))


def targets(labels, hw, sigma):
    """Gaussian heatmaps at the output resolution (cell centres map to frame pixels
    as u = (c + 0.5) * 640 / w - 0.5)."""
    h, w = hw
    n = labels.shape[0]
    ys = torch.arange(h, dtype=torch.float32).view(1, h, 1)
    xs = torch.arange(w, dtype=torch.float32).view(1, 1, w)
    cx = ((labels[:, 1] + 0.5) * w / FULL_W - 0.5).view(n, 1, 1)
    cy = ((labels[:, 2] + 0.5) * h / FULL_H - 0.5).view(n, 1, 1)
    g = torch.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) / (2.0 * sigma * sigma))
    return (g * labels[:, 0].view(n, 1, 1)).unsqueeze(1)


def augment(x, lab, rng):
    """Mirror (the spinous process may lie left or right), gain and gamma, noise."""
    n = x.shape[0]
    flip = torch.from_numpy(rng.random(n) < 0.5)
    x = x.clone()
    lab = lab.clone()
    x[flip] = torch.flip(x[flip], dims=[3])
    lab[flip, 1] = torch.where(lab[flip, 0] > 0, (FULL_W - 1) - lab[flip, 1], lab[flip, 1])
    gain = torch.from_numpy(rng.uniform(0.8, 1.2, n).astype(np.float32)).view(n, 1, 1, 1)
    gamma = torch.from_numpy(rng.uniform(0.8, 1.25, n).astype(np.float32)).view(n, 1, 1, 1)
    x = torch.clamp(x * gain, 0, 1) ** gamma
    x = torch.clamp(x + 0.02 * torch.randn_like(x), 0, 1)
    return x, lab


def evaluate(net, x_all, lab_all, hw, threshold=None, batch=128):
    """Errors (mm) on visible frames and peak values; threshold picked on these when None."""
    net.eval()
    peaks, pos = [], []
    with torch.no_grad():
        for i in range(0, x_all.shape[0], batch):
            x = torch.from_numpy(x_all[i:i + batch]).float().unsqueeze(1) / 255.0
            hm = torch.sigmoid(net(x))[:, 0].numpy()
            for m in hm:
                r, c = np.unravel_index(np.argmax(m), m.shape)
                pk = m[r, c]
                lg = np.log(np.maximum(m, 1e-6))

                def off(a, b, cc):
                    den = a - 2 * b + cc
                    return float(np.clip(0.5 * (a - cc) / den, -0.5, 0.5)) if den < 0 else 0.0

                fx = c + (off(lg[r, c - 1], lg[r, c], lg[r, c + 1]) if 0 < c < m.shape[1] - 1 else 0.0)
                fy = r + (off(lg[r - 1, c], lg[r, c], lg[r + 1, c]) if 0 < r < m.shape[0] - 1 else 0.0)
                u = (fx + 0.5) * FULL_W / m.shape[1] - 0.5
                v = (fy + 0.5) * FULL_H / m.shape[0] - 0.5
                peaks.append(pk)
                pos.append((u, v))
    peaks = np.asarray(peaks)
    pos = np.asarray(pos)
    vis = lab_all[:, 0] > 0.5
    if threshold is None:
        best = (-1e9, 0.5)
        for t in np.linspace(0.05, 0.95, 91):
            det, fp = np.mean(peaks[vis] >= t), np.mean(peaks[~vis] >= t) if (~vis).any() else 0.0
            score = det - 2.0 * fp  # false positives steer the probe wrongly: weigh them double
            if score > best[0]:
                best = (score, float(t))
        threshold = best[1]
    detected = peaks >= threshold
    err = np.hypot(pos[:, 0] - lab_all[:, 1], pos[:, 1] - lab_all[:, 2]) * 0.125
    sel = vis & detected
    return {
        "threshold": float(threshold),
        "frames": int(len(peaks)),
        "visible": int(vis.sum()),
        "median_error_mm": float(np.median(err[sel])) if sel.any() else None,
        "p95_error_mm": float(np.percentile(err[sel], 95)) if sel.any() else None,
        "detection_rate": float(detected[vis].mean()) if vis.any() else None,
        "false_positive_rate": float(detected[~vis].mean()) if (~vis).any() else None,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", nargs="+", required=True, help="synth-us folders for training")
    ap.add_argument("--val", nargs="+", required=True, help="synth-us folders for validation and the threshold")
    ap.add_argument("--out", required=True, help="ONNX file to write; the settings go to the .json beside it")
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--sigma", type=float, default=1.0, help="Gaussian of the target heatmap (output cells)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--time-limit-min", type=float, default=12.0,
                    help="stop after the epoch in which CPU time / threads passes this (minutes)")
    ap.add_argument("--command", default="", help="the command line that produced the data (recorded)")
    a = ap.parse_args()

    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    random.seed(a.seed)
    t_start = time.time()

    def load_all(dirs):
        xs, ls, metas = [], [], []
        for d in dirs:
            x, l, m = load_folder(d)
            xs.append(x)
            ls.append(l)
            metas.append(m)
        return np.concatenate(xs), np.concatenate(ls), metas

    x_tr, l_tr, m_tr = load_all(a.train)
    x_va, l_va, m_va = load_all(a.val)
    in_h, in_w = x_tr.shape[1:]
    if x_va.shape[1:] != (in_h, in_w):
        sys.exit("train_detector: training and validation images differ in size")
    net = HeatmapNet()
    with torch.no_grad():
        hw = tuple(net(torch.zeros(1, 1, in_h, in_w)).shape[2:])
    n_params = sum(p.numel() for p in net.parameters())
    print(f"train_detector: {len(x_tr)} training frames ({int(l_tr[:, 0].sum())} visible), {len(x_va)} validation, "
          f"input {in_w}x{in_h}, heatmap {hw[1]}x{hw[0]}, {n_params} parameters", flush=True)

    opt = torch.optim.AdamW(net.parameters(), lr=a.lr, weight_decay=1e-4)
    steps_per_epoch = math.ceil(len(x_tr) / a.batch)
    total = a.epochs * steps_per_epoch
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=a.lr, total_steps=total, pct_start=0.15)
    x_tr_t = torch.from_numpy(x_tr)
    l_tr_t = torch.from_numpy(l_tr)
    history = []
    epochs_done = 0
    stopped_early = False
    for ep in range(a.epochs):
        net.train()
        perm = torch.from_numpy(rng.permutation(len(x_tr)))
        t0 = time.time()
        run = 0.0
        for s in range(steps_per_epoch):
            idx = perm[s * a.batch:(s + 1) * a.batch]
            x = x_tr_t[idx].float().unsqueeze(1) / 255.0
            lab = l_tr_t[idx]
            x, lab = augment(x, lab, rng)
            tgt = targets(lab, hw, a.sigma)
            logit = net(x)
            # Pixel-wise BCE (positives up-weighted) plus a term on the peak, which is the confidence.
            w = 1.0 + 20.0 * tgt
            loss = F.binary_cross_entropy_with_logits(logit, tgt, weight=w)
            peak = logit.flatten(1).max(1).values
            loss = loss + 0.1 * F.binary_cross_entropy_with_logits(peak, lab[:, 0])
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            run += loss.item()
        val = evaluate(net, x_va, l_va, hw)
        epochs_done = ep + 1
        history.append({"epoch": ep + 1, "loss": run / steps_per_epoch, "seconds": time.time() - t0, "val": val})
        print(f"epoch {ep + 1}/{a.epochs}: loss {run / steps_per_epoch:.4f} ({time.time() - t0:.0f} s, cpu "
              f"{time.process_time():.0f} s so far), val median "
              f"{val['median_error_mm']} mm, p95 {val['p95_error_mm']} mm, detection {val['detection_rate']}, "
              f"false positives {val['false_positive_rate']} at threshold {val['threshold']:.2f}", flush=True)
        # The limit counts CPU time per thread (= wall time on otherwise idle cores).
        if time.process_time() / a.threads / 60.0 > a.time_limit_min and ep + 1 < a.epochs:
            print("train_detector: time limit reached, stopping", flush=True)
            stopped_early = True
            break

    final = evaluate(net, x_va, l_va, hw)
    net.eval()
    out = a.out
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    torch.onnx.export(Exported(net), torch.zeros(1, 1, in_h, in_w), out, input_names=["image"],
                      output_names=["heatmap"], opset_version=11, do_constant_folding=True)
    settings = {
        "model": os.path.basename(out),
        "contract": "input 1x1xHxW float: grey frame resized (area) to W x H, scaled to 0..1; output 1x1xhxw "
                    "heatmap in 0..1; detection = arg-max (sub-cell parabola on the log), confidence = peak",
        "input_width": int(in_w),
        "input_height": int(in_h),
        "heatmap_width": int(hw[1]),
        "heatmap_height": int(hw[0]),
        "threshold": final["threshold"],
        "target_sigma_cells": a.sigma,
        "architecture": "encoder 8-16-24-32 channels to stride 8 (dilated context), decoder with two nearest "
                        "upsamplings and skips to stride 2, sigmoid",
        "parameters": int(n_params),
        "training": {
            "train_folders": [os.path.basename(os.path.normpath(d)) for d in a.train],
            "val_folders": [os.path.basename(os.path.normpath(d)) for d in a.val],
            "train_data": [{k: m[k] for k in ("subject", "frames", "seed", "visible_frames")} for m in m_tr],
            "val_data": [{k: m[k] for k in ("subject", "frames", "seed", "visible_frames")} for m in m_va],
            "epochs": epochs_done,
            "epochs_requested": a.epochs,
            "stopped_early": stopped_early,
            "batch": a.batch,
            "optimizer": "AdamW, one-cycle learning rate",
            "max_lr": a.lr,
            "loss": "pixel BCE on the Gaussian target (positives x21) + 0.1 BCE of the peak logit vs visible",
            "augmentation": "mirror, gain 0.8-1.2, gamma 0.8-1.25, noise 0.02",
            "threads": a.threads,
            "seed": a.seed,
            "torch": torch.__version__,
            "seconds": round(time.time() - t_start, 1),
            "cpu_seconds": round(time.process_time(), 1),
            "command": a.command,
            "history": history,
        },
        "validation": final,
    }
    with open(os.path.splitext(out)[0] + ".json", "w") as f:
        json.dump(settings, f, indent=2)
        f.write("\n")
    print(f"train_detector: wrote {out} ({os.path.getsize(out)} bytes) in {time.time() - t_start:.0f} s; "
          f"validation {final}", flush=True)


if __name__ == "__main__":
    main()
