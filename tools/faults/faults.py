#!/usr/bin/env python3
"""Fault scenarios: a clean simulated EuRoC sequence, damaged in one way per scenario, run through
`sulvio run`; a table of whether the run survived (exit 0, a summary, a finite trajectory), its ATE
against the clean run's, the poses lost, the restarts, and the warning that says what happened.

Each scenario's folder is the clean one with every file a symbolic link, except the files the
scenario changes (so 18 scenarios cost a few MB, not 18 copies of the images).

    faults.py SULVIO --gt GT --calib CALIB --out DIR [--seconds S] [--only NAME...] [--markdown FILE]
"""
import argparse
import json
import math
import os
import random
import re
import shutil
import struct
import subprocess
import sys
import time
import zlib

FRAME_S = 12.0      # where the damage starts, seconds after the first frame (after initialization)
EXTRINSIC_DEG = 2.0


# --- files ---------------------------------------------------------------------------------------

def png_gray(path, width, height, value):
    """A valid 8-bit grayscale PNG of one value."""
    row = b"\x00" + bytes([value]) * width
    raw = zlib.compress(row * height, 9)

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    data = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)) + chunk(b"IDAT", raw) + chunk(b"IEND", b"")
    replace(path, data)


def replace(path, data):
    """Write a file where the clone has a symbolic link (never through the link into the clean folder)."""
    if os.path.islink(path) or os.path.exists(path):
        os.remove(path)
    with open(path, "wb") as f:
        f.write(data)


def clone(src, dst):
    if os.path.exists(dst):
        shutil.rmtree(dst)
    shutil.copytree(src, dst, symlinks=False, copy_function=lambda s, d: os.symlink(os.path.abspath(s), d))


def read_rows(path):
    lines = open(path).read().splitlines()
    header = [l for l in lines if l.startswith("#")]
    rows = [l for l in lines if l and not l.startswith("#")]
    return header, rows


def write_rows(path, header, rows):
    replace(path, ("\n".join(header + rows) + "\n").encode())


def stamp(row):
    return int(row.split(",")[0])


# --- scenarios -----------------------------------------------------------------------------------

class Seq:
    """The clean sequence's stamps and image names."""

    def __init__(self, root):
        self.root = root
        self.mav0 = os.path.join(root, "mav0")
        _, self.cam0 = read_rows(os.path.join(self.mav0, "cam0", "data.csv"))
        self.t0 = stamp(self.cam0[0])
        self.k = next(i for i, r in enumerate(self.cam0) if stamp(r) - self.t0 >= FRAME_S * 1e9)

    def image(self, d, cam, i):
        return os.path.join(d, "mav0", "cam%d" % cam, "data", self.cam0[i].split(",")[1].strip())

    def frames_from(self, seconds):
        """Indices of the frames in [k, k + seconds)."""
        tk = stamp(self.cam0[self.k])
        return [i for i in range(self.k, len(self.cam0)) if stamp(self.cam0[i]) - tk < seconds * 1e9]


def drop_images(seq, d, cams, seconds):
    for i in seq.frames_from(seconds):
        for c in cams:
            os.remove(seq.image(d, c, i))


def imu_edit(seq, d, edit):
    p = os.path.join(d, "mav0", "imu0", "data.csv")
    header, rows = read_rows(p)
    write_rows(p, header, edit(rows))


def imu_gap(seconds):
    def apply(seq, d):
        tk = stamp(seq.cam0[seq.k])
        imu_edit(seq, d, lambda rows: [r for r in rows if not tk < stamp(r) <= tk + seconds * 1e9])
    return apply


def imu_late(seq, d):
    imu_edit(seq, d, lambda rows: [r for r in rows if stamp(r) >= seq.t0 + 2e9])


def cam_rows_edit(seq, d, edit):
    for c in (0, 1):
        p = os.path.join(d, "mav0", "cam%d" % c, "data.csv")
        header, rows = read_rows(p)
        write_rows(p, header, edit(rows))


def imu_index(seq, rows):
    """The first IMU row at or after frame k."""
    tk = stamp(seq.cam0[seq.k])
    return next(i for i, r in enumerate(rows) if stamp(r) >= tk)


def duplicate(seq, d):
    cam_rows_edit(seq, d, lambda rows: rows[:seq.k + 1] + [rows[seq.k]] + rows[seq.k + 1:])
    imu_edit(seq, d, lambda rows: (lambda j: rows[:j + 1] + [rows[j]] + rows[j + 1:])(imu_index(seq, rows)))


def out_of_order(seq, d):
    def swap(rows, i):
        rows = list(rows)
        rows[i], rows[i + 1] = rows[i + 1], rows[i]
        return rows
    cam_rows_edit(seq, d, lambda rows: swap(rows, seq.k))
    imu_edit(seq, d, lambda rows: swap(rows, imu_index(seq, rows)))


def time_jump(seq, d):
    """A recording pause: every stamp after frame k (images, IMU, ground truth) 3 s later."""
    tk = stamp(seq.cam0[seq.k])
    jump = 3 * 10**9

    def shift(rows):
        out = []
        for r in rows:
            t = stamp(r)
            out.append(r if t <= tk else str(t + jump) + r[r.index(","):])
        return out
    cam_rows_edit(seq, d, shift)
    imu_edit(seq, d, shift)
    p = os.path.join(d, "mav0", "state_groundtruth_estimate0", "data.csv")
    header, rows = read_rows(p)
    write_rows(p, header, shift(rows))


def corrupt_png(seq, d):
    p = seq.image(d, 0, seq.k)
    n = os.path.getsize(os.path.realpath(p))
    rnd = random.Random(7)  # the same bytes every run
    replace(p, bytes(rnd.getrandbits(8) for _ in range(n)))


def truncated_png(seq, d):
    p = seq.image(d, 0, seq.k)
    data = open(os.path.realpath(p), "rb").read()
    replace(p, data[:len(data) * 2 // 5])


def wrong_size(seq, d):
    png_gray(seq.image(d, 0, seq.k), 640, 480, 90)


def black(seconds):
    def apply(seq, d):
        for i in seq.frames_from(seconds):
            for c in (0, 1):
                png_gray(seq.image(d, c, i), 752, 480, 0)
    return apply


def wrong_extrinsic(axis):
    """cam1's T_BS rotated by EXTRINSIC_DEG about cam1's x axis (the baseline: the epipolar lines
    tilt) or its y axis (the image's vertical: only the disparities change)."""
    return lambda seq, d: rotate_cam1(d, axis)


def rotate_cam1(d, axis):
    p = os.path.join(d, "mav0", "cam1", "sensor.yaml")
    text = open(os.path.realpath(p)).read()
    m = re.search(r"(T_BS:.*?data:\s*\[)([^\]]*)(\])", text, re.S)
    T = [float(x) for x in m.group(2).replace("\n", " ").split(",")]
    a = math.radians(EXTRINSIC_DEG)
    c, s_ = math.cos(a), math.sin(a)
    Rx = [[1, 0, 0], [0, c, -s_], [0, s_, c]] if axis == "x" else [[c, 0, s_], [0, 1, 0], [-s_, 0, c]]
    R = [[T[4 * i + j] for j in range(3)] for i in range(3)]
    R2 = [[sum(R[i][k] * Rx[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
    for i in range(3):
        for j in range(3):
            T[4 * i + j] = R2[i][j]
    data = ", ".join("%.17g" % x for x in T)
    replace(p, (text[:m.start(2)] + data + text[m.end(2):]).encode())


SCENARIOS = [
    # name, what it does, how, the warning that must say so (regex)
    ("clean", "the sequence as rendered", None, None),
    ("frame_dropped", "one stereo frame's two images missing", lambda s, d: drop_images(s, d, (0, 1), 0.01), r"data\.csv:\d+: listed image \S+ not found"),
    ("frames_dropped_1s", "1 s of frames missing (20 stereo frames)", lambda s, d: drop_images(s, d, (0, 1), 1.0), r"data\.csv:\d+: listed image \S+ not found"),
    ("cam1_missing", "one cam1 image missing, cam0 present", lambda s, d: drop_images(s, d, (1,), 0.01), r"image \d+ has no cam1 partner"),
    ("imu_gap_50ms", "IMU samples missing for 50 ms", imu_gap(0.05), r"IMU gap of 0\.05"),
    ("imu_gap_200ms", "IMU samples missing for 200 ms", imu_gap(0.2), r"IMU gap of 0\.2"),
    ("imu_gap_500ms", "IMU samples missing for 500 ms", imu_gap(0.5), r"IMU gap of 0\.5"),
    ("imu_starts_late", "IMU starts 2 s after the first image", imu_late, r"no IMU samples around this frame"),
    ("duplicate_stamps", "a cam0/cam1 row and an IMU row repeated", duplicate, r"data\.csv:\d+: duplicate timestamp"),
    ("out_of_order", "two cam rows and two IMU rows swapped", out_of_order, r"data\.csv:\d+: timestamp \d+ (goes backwards|is after the next row's)"),
    ("time_jump_3s", "every stamp after 12 s moved 3 s later (a recording pause)", time_jump, r"IMU gap of 3\.0"),
    ("corrupt_png", "one cam0 image replaced by random bytes", corrupt_png, r"data\.csv:\d+: \d+\.png: cannot decode image"),
    ("truncated_png", "one cam0 image cut to 40%", truncated_png, r"data\.csv:\d+: \d+\.png: cannot decode image"),
    ("wrong_size", "one cam0 image 640x480 instead of 752x480", wrong_size, r"\.png is 640x480"),
    ("black_2s", "2 s of black frames in both cameras", black(2.0), r"bridging by the IMU"),
    ("fast_2x", "the trajectory replayed at twice its speed", "fast", None),
    ("cam1_extrinsic_2deg", "cam1/sensor.yaml rotated 2 deg about the baseline (x)", wrong_extrinsic("x"), r"epipolar check"),
    ("cam1_extrinsic_2deg_y", "cam1/sensor.yaml rotated 2 deg about its y axis", wrong_extrinsic("y"), r"epipolar check"),
]


# --- running -------------------------------------------------------------------------------------

def finite_numbers(obj):
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all(finite_numbers(v) for v in obj.values())
    if isinstance(obj, list):
        return all(finite_numbers(v) for v in obj)
    return True


def run_one(sulvio, folder, out, timeout, config=None):
    t = time.time()
    log_path = out + ".log"
    with open(log_path, "w") as log:
        try:
            rc = subprocess.run([sulvio, "run", folder, "--deterministic", "--no-progress", "--out", out] + (["--config", config] if config else []),
                                stdout=log, stderr=subprocess.STDOUT, timeout=timeout).returncode
        except subprocess.TimeoutExpired:
            rc = "timeout"
    log = open(log_path, errors="replace").read()
    res = {"rc": rc, "wall_s": time.time() - t, "log": log_path}
    summary_path = os.path.join(out, "summary.json")
    res["summary"] = json.load(open(summary_path)) if os.path.exists(summary_path) else None
    poses, finite = 0, True
    traj = os.path.join(out, "trajectory.txt")
    if os.path.exists(traj):
        for line in open(traj):
            if line.startswith("#") or not line.strip():
                continue
            vals = [float(x) for x in line.split()]
            finite = finite and len(vals) == 8 and all(math.isfinite(v) for v in vals)
            poses += 1
    res["poses"], res["finite"] = poses, finite and (res["summary"] is None or finite_numbers(res["summary"]))
    res["warnings"] = [l for l in log.splitlines() if "warn" in l.lower() or "error" in l.lower()]
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sulvio")
    ap.add_argument("--gt", required=True, help="ground truth the sequence is rendered from (TUM)")
    ap.add_argument("--calib", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--start", type=float, default=10.0)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--preset", default="medium")
    ap.add_argument("--only", nargs="*", help="scenario names (clean always runs)")
    ap.add_argument("--timeout", type=float, default=900.0)
    ap.add_argument("--markdown", help="also write the table here")
    ap.add_argument("--config", help="estimator config for every run")
    ap.add_argument("--ate-bound-mm", type=float, help="fail a scenario whose ATE exceeds this (or has none); not the wrong-extrinsic ones")
    a = ap.parse_args()
    names = [n for n, _, _, _ in SCENARIOS]
    unknown = [n for n in (a.only or []) if n not in names]
    if unknown:
        ap.error("unknown scenario(s) %s; known: %s" % (", ".join(unknown), ", ".join(names)))
    os.makedirs(a.out, exist_ok=True)
    # The rendered sequences are reused (--if-missing) only under the very parameters they were made with.
    tag = "%s_%gs_from_%gs_%s_seed%d" % (os.path.splitext(os.path.basename(a.gt))[0], a.seconds, a.start, a.preset, a.seed)
    base = os.path.join(a.out, "clean_" + tag)
    sim = [a.sulvio, "-q", "simulate", "--calib", a.calib, "--seed", str(a.seed), "--preset", a.preset, "--if-missing"]
    subprocess.run(sim + ["--trajectory", a.gt, "--out", base, "--start", str(a.start), "--seconds", str(a.seconds)], check=True,
                   stdout=subprocess.DEVNULL)
    seq = Seq(base)
    rows = []
    clean = None
    for name, what, how, expect in SCENARIOS:
        if a.only and name != "clean" and name not in a.only:
            continue
        folder = (os.path.join(a.out, "data_" + name) if how != "fast" else os.path.join(a.out, "data_fast_2x_" + tag)) if how else base
        if how == "fast":
            # Time compressed by 2 about the trajectory's first stamp, then rendered like the clean one.
            fast_gt = os.path.join(a.out, "gt_2x.txt")
            with open(a.gt) as f, open(fast_gt, "w") as g:
                t_first = None
                for line in f:
                    if line.startswith("#") or not line.strip():
                        g.write(line)
                        continue
                    parts = line.split()
                    t = float(parts[0])
                    t_first = t if t_first is None else t_first
                    g.write(" ".join(["%.9f" % (t_first + (t - t_first) / 2)] + parts[1:]) + "\n")
            subprocess.run(sim + ["--trajectory", fast_gt, "--out", folder, "--start", str(a.start / 2), "--seconds", str(a.seconds)],
                           check=True, stdout=subprocess.DEVNULL)
        elif how:
            clone(base, folder)
            how(seq, folder)
        r = run_one(a.sulvio, folder, os.path.join(a.out, "run_" + name), a.timeout, a.config)
        s = r["summary"] or {}
        ate = s.get("eval", {}).get("ate_se3_rmse_m") if s else None
        r.update(name=name, what=what, ate=ate, restarts=s.get("restarts"), frames=s.get("frames"),
                 survived=r["rc"] == 0 and bool(s) and r["finite"])
        matched = [w for w in r["warnings"] if expect and re.search(expect, w)]
        r["said"] = (matched[0] if matched else "") if expect else ""
        r["said_ok"] = bool(matched) if expect else True
        if name == "clean":
            clean = r
        rows.append(r)
        print("%-20s rc %-4s poses %5d  ATE %s  restarts %s  warnings %d  %s" % (
            name, r["rc"], r["poses"], "%.4f" % ate if ate is not None else "-", r["restarts"], len(r["warnings"]),
            r["said"][:110]), flush=True)

    def short(w):
        w = re.sub(r"^\[[^\]]*\] \[[^\]]*\] ", "", w)
        w = w.replace(a.out + "/", "")
        return (w[:117] + "...") if len(w) > 120 else w
    lines = ["| scenario | what | survived | ATE [mm] | ATE clean [mm] | poses lost vs clean | restarts | warnings | what it said |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lost = clean["poses"] - r["poses"] if clean else 0
        lines.append("| %s | %s | %s | %s | %s | %d | %s | %d | %s |" % (
            r["name"], r["what"], "yes" if r["survived"] else "**no** (rc %s)" % r["rc"],
            "%.1f" % (1e3 * r["ate"]) if r["ate"] is not None else "-",
            "%.1f" % (1e3 * clean["ate"]) if clean and clean["ate"] is not None else "-",
            lost, r["restarts"] if r["restarts"] is not None else "-", len(r["warnings"]),
            ("`" + short(r["said"]).replace("|", "/") + "`") if r["said"] else ("**nothing matching**" if not r["said_ok"] else "")))
    table = "\n".join(lines)
    print()
    print(table)
    if a.markdown:
        with open(a.markdown, "w") as f:
            f.write(table + "\n")
    bad = [r["name"] for r in rows if not r["survived"] or not r["said_ok"]]
    if a.ate_bound_mm is not None:
        for r in rows:
            if not r["name"].startswith("cam1_extrinsic") and (r["ate"] is None or 1e3 * r["ate"] > a.ate_bound_mm):
                bad.append(r["name"] + " (ATE above %g mm)" % a.ate_bound_mm)
    if bad:
        print("\nnot survived or not reported: " + ", ".join(bad))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
