#!/usr/bin/env python3
"""Realism comparison: the same `sulvio track` statistics on a real EuRoC folder and on a simulated
span of the same sequence, side by side, each simulated figure within +-TOL of the real one or
flagged. Prints the table (markdown) and exits 1 when a statistic is out of bounds (--check).

  realism.py SULVIO --real DIR --sim DIR [--json OUT] [--markdown OUT] [--tol 0.2] [--check]
             [--simulate GT CALIB --preset P --seed N --seconds S|auto [--without CAUSE...]]

With --simulate, DIR of --sim is first rendered from the ground truth GT and calibration CALIB.
--seconds auto (the default) renders from GT's start to the last real frame, and the real folder is
tracked over the frames the simulated span covers: the two spans are the same stretch of the
sequence, so that the track lengths are cut off by the end alike and neither holds motion the other
lacks (the real V1_01 frames end at rest 0.5 s before the MAV takes off; 4.5 s from GT's start
included the take-off).
--seed takes a list (1,2,3,4): one simulated folder per seed (DIR_seedN), and the table compares
the real figure with the mean over the seeds, with their range, the mean's standard error and the
number of rooms whose figure is below the real one. The real room is one room; each seed draws
another, and single rooms differ a lot (stereo matches 88 to 154 per frame over seeds 1-4): a row
out of bounds by less than two standard errors may be the draw of rooms, and a real figure beyond
every room is what no draw explains.

The statistics: stereo matches and stereo failures by check per frame, temporal losses per frame
(KLT, and the alignment with the reference patch), the share of tracks per length bin, each camera's image mean, standard deviation, saturated
share, gradient-magnitude shares, exposure steps (and those undone at the next update) and brightness drift,
the median and 90th percentile of the quality signals, the stereo matches' depth (10th
percentile, median, 90th), and cam1's brightness over cam0's at the stereo matches: its log's slope
left to right and top to bottom per image width (the cameras' vignetting centres).
"""
import argparse, json, os, subprocess, sys

def track(sulvio, folder, out_json, frames, start=0, extra=()):
    """`sulvio track --gyro zero-bias` over FRAMES stereo pairs (0: all) from START, with EXTRA
    arguments; its JSON summary. Exits with its output when it fails."""
    cmd = [sulvio, "track", folder, "--no-per-frame", "--json", out_json, "--gyro", "zero-bias"] + list(extra)
    if start:
        cmd += ["--start", str(start)]
    if frames:
        cmd += ["--frames", str(frames)]
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if r.returncode != 0:
        sys.exit("sulvio track failed on %s:\n%s" % (folder, r.stdout))
    with open(out_json) as f:
        return json.load(f)

def rows(j):
    """(name, value, kind) per statistic; kind 'rel' compares by ratio, 'abs:X' by difference <= X."""
    out = [("stereo matches per frame", j["mean_stereo_matches"], "rel")]
    for k, name in (("klt_lost", "KLT lost"), ("right_to_left", "right-to-left"), ("epipolar", "epipolar")):
        out.append(("stereo failures per frame: " + name, j["stereo_failures_per_frame"][k], "rel"))
    out.append(("temporal KLT losses per frame", j["temporal_losses_per_frame"]["klt"], "rel"))
    out.append(("temporal losses per frame: reference alignment", j["temporal_losses_per_frame"]["refinement"], "rel"))
    h = j["track_length_histogram"]
    total = max(1, sum(h))
    labels = ["1", "2-3", "4-7", "8-15", "16-31", "32-63", "64+"]
    for b, lab in enumerate(labels):
        out.append(("share of tracks, length " + lab, h[b] / total, "abs:0.05"))
    for cam in ("cam0", "cam1"):
        im = j["images"][cam]
        out.append((cam + " image mean, DN", im["mean_dn"], "rel"))
        out.append((cam + " image std, DN", im["std_dn"], "rel"))
        out.append((cam + " saturated share (>= 250 DN)", im["saturated_share"], "rel"))
        for e in ("1", "4", "16"):
            out.append((cam + " gradient below %s DN/px" % e, im["gradient_below_" + e], "rel"))
        out.append((cam + " exposure steps (>= 0.6%) per 100 frames", im.get("exposure_steps_per_100_frames"), "rel"))
        out.append((cam + " frame-to-frame brightness change (no step), std %", im.get("brightness_change_std_pct"), "rel"))
        out.append((cam + " exposure steps undone 3 frames later, per 100 frames", im.get("exposure_steps_undone_per_100_frames"), "rel"))
        out.append((cam + " brightness drift over 40 frames (no step), RMS %", im.get("brightness_drift_40_frames_rms_pct"), "rel"))
    for k, name in (("detector_score", "detector score"), ("gradient_dn_px", "gradient strength, DN/px"),
                    ("klt_residual_dn", "KLT residual, DN"), ("epipolar_px", "stereo epipolar error, px")):
        q = j["quality_signals"][k]
        out.append((name + ", median", q["median"], "rel"))
        out.append((name + ", 90th percentile", q["p90"], "rel"))
    # The two cameras' photometric difference across the image: cam1's brightness over cam0's at the
    # stereo matches, its log fitted linearly (the vignettes' centres).
    r = j.get("stereo_brightness_ratio") or {}
    out.append(("cam1 / cam0 brightness, log, slope left to right per width", r.get("x_slope_per_width"), "rel"))
    out.append(("cam1 / cam0 brightness, log, slope top to bottom per width", r.get("y_slope_per_width"), "rel"))
    # How far the scene is: the stereo matches' depth (triangulated through each folder's sensor.yaml).
    d = j.get("stereo_depth_m") or {}
    for k, name in (("p10", "10th percentile"), ("median", "median"), ("p90", "90th percentile")):
        out.append(("stereo depth along cam0's axis, m, " + name, d.get(k), "rel"))
    return out

def stereo_pairs(folder):
    """The stereo pairs of an EuRoC folder (DIR or DIR/mav0) as `sulvio track` makes them (its --start
    counts these): (timestamp ns, cam0 image, cam1 image) for the stamps that both cameras' data.csv
    list and whose images are there, sorted."""
    base = folder if os.path.isdir(os.path.join(folder, "cam0")) else os.path.join(folder, "mav0")
    listed = []
    for cam in ("cam0", "cam1"):
        path = os.path.join(base, cam, "data.csv")
        if not os.path.isfile(path):
            sys.exit("%s: missing (an EuRoC folder lists each camera's images there)" % path)
        stamps = {}
        with open(path) as f:
            for n, line in enumerate(f, 1):
                line = line.strip()
                if not line or line.startswith("#"):
                    continue
                fields = [x.strip() for x in line.split(",")]
                try:
                    t = int(fields[0])
                except ValueError:
                    sys.exit("%s:%d: not a timestamp: %s" % (path, n, line[:60]))
                image = os.path.join(base, cam, "data", fields[1] if len(fields) > 1 else "%d.png" % t)
                if os.path.isfile(image):
                    stamps[t] = image
        listed.append(stamps)
    out = [(t, listed[0][t], listed[1][t]) for t in sorted(set(listed[0]) & set(listed[1]))]
    if not out:
        sys.exit("%s: no stereo frames (cam0 and cam1 with the same timestamp, images present)" % base)
    return out

def write_report(text, results, markdown=None, json_out=None):
    """The probes' output: the markdown table on stdout and in MARKDOWN, the rows as JSON in JSON_OUT."""
    sys.stdout.write(text)
    if markdown:
        with open(markdown, "w") as f:
            f.write(text)
    if json_out:
        with open(json_out, "w") as f:
            json.dump(results, f, indent=1)

def folder_spec(spec):
    """NAME=DIR[@START] (the probes' --folder): (name, dir, start); exits naming the spec or the folder
    when it is malformed or DIR holds no mav0/."""
    name, sep, path = spec.partition("=")
    if not sep or not name or not path:
        sys.exit("--folder %s: NAME=DIR[@START]" % spec)
    start = 0
    if "@" in path:
        head, _, tail = path.rpartition("@")
        if tail.isdigit():
            path, start = head, int(tail)
    if not os.path.isdir(os.path.join(path, "mav0")):
        sys.exit("%s: not an EuRoC folder (no mav0/)" % path)
    return name, path, start

def frame_times(folder):
    """The stereo frames' timestamps (ns) of an EuRoC folder, sorted (stereo_pairs)."""
    return [t for t, _, _ in stereo_pairs(folder)]

def first_pose_ns(gt):
    """The first timestamp (ns) of a trajectory: TUM text (seconds) or EuRoC csv (ns)."""
    with open(gt) as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            field = line.replace(",", " ").split()[0]
            try:
                return int(field) if "," in line else int(round(float(field) * 1e9))
            except ValueError:
                sys.exit("%s:%d: not a timestamp: %s" % (gt, n, field[:40]))
    sys.exit("%s: no poses" % gt)

def bound(real, kind, tol):
    """The interval within() accepts, (lo, hi): real +-X for 'abs:X', real x (1 +-tol) for a ratio;
    (None, None) where it is not one (no real figure, or 0 for a ratio)."""
    if real is None:
        return None, None
    if kind.startswith("abs:"):
        return real - float(kind[4:]), real + float(kind[4:])
    if real == 0:
        return None, None
    return tuple(sorted((real * (1.0 - tol), real * (1.0 + tol))))

def within(real, sim, kind, tol):
    if real is None or sim is None:  # an empty statistic (JSON null)
        return False
    lo, hi = bound(real, kind, tol)
    if lo is None:  # a ratio to 0
        return sim == 0
    return lo <= sim <= hi

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("sulvio")
    ap.add_argument("--real", required=True)
    ap.add_argument("--sim", required=True)
    ap.add_argument("--frames", type=int, default=0, help="track at most N frames of each")
    ap.add_argument("--tol", type=float, default=0.2)
    ap.add_argument("--json")
    ap.add_argument("--markdown")
    ap.add_argument("--check", action="store_true", help="exit 1 if a statistic is out of bounds")
    ap.add_argument("--only", nargs="*", help="check only statistics whose name contains one of these")
    ap.add_argument("--simulate", nargs=2, metavar=("GT", "CALIB"))
    ap.add_argument("--preset", default="euroc")
    ap.add_argument("--seed", default="3", help="a seed, or a comma-separated list (the table holds their mean)")
    ap.add_argument("--seconds", default="auto", help="span simulated from GT's start, or auto: to the last real frame")
    ap.add_argument("--without", nargs="+", action="extend", default=[], help="causes to switch off (repeatable)")
    a = ap.parse_args()
    seeds = [x.strip() for x in a.seed.split(",") if x.strip()]
    if not seeds or not all(x.isdigit() for x in seeds) or len(set(seeds)) != len(seeds):
        sys.exit("--seed: expected a seed or a comma-separated list of distinct seeds, got '%s'" % a.seed)
    if len(seeds) > 1 and not a.simulate:
        sys.exit("--seed with several seeds needs --simulate (one folder per seed)")
    folders = [a.sim] if len(seeds) == 1 else ["%s_seed%s" % (a.sim, x) for x in seeds]
    real_start, real_frames = 0, a.frames
    span_auto = a.seconds == "auto" and bool(a.simulate)  # without --simulate, --seconds has no use
    if span_auto:
        real_t = frame_times(a.real)
        half = (real_t[-1] - real_t[0]) // max(1, 2 * (len(real_t) - 1))  # half a frame period
        seconds = (real_t[-1] + half - first_pose_ns(a.simulate[0])) * 1e-9
        if seconds <= 0:
            sys.exit("--seconds auto: the real frames end before %s starts" % a.simulate[0])
        a.seconds = "%.6f" % seconds
    if a.simulate:
        for seed, folder in zip(seeds, folders):
            cmd = [a.sulvio, "simulate", "--trajectory", a.simulate[0], "--calib", a.simulate[1], "--out", folder, "--seconds", a.seconds,
                   "--seed", seed, "--preset", a.preset, "--overwrite"]
            for w in a.without:
                cmd += ["--without", w]
            r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            if r.returncode != 0:
                sys.exit("sulvio simulate failed:\n" + r.stdout)
    tmp = os.path.join(os.path.dirname(os.path.abspath(a.json or a.markdown or "realism.json")), ".realism")
    os.makedirs(tmp, exist_ok=True)
    if span_auto:
        # The real frames within the simulated span (half a period either side).
        sim_t = frame_times(folders[0])
        inside = [k for k, t in enumerate(real_t) if sim_t[0] - half <= t <= sim_t[-1] + half]
        if not inside:
            sys.exit("no real frame within the simulated span")
        real_start = inside[0]
        real_frames = len(inside) if not a.frames else min(a.frames, len(inside))
    real = track(a.sulvio, a.real, os.path.join(tmp, "real.json"), real_frames, real_start)
    sims = [track(a.sulvio, f, os.path.join(tmp, "sim%d.json" % k), a.frames) for k, f in enumerate(folders)]
    per_seed = [rows(j) for j in sims]
    multi = len(sims) > 1
    if multi:
        lines = ["| statistic | real | sim, mean of %d seeds | sim / real | within | sim range over the seeds | standard error of the mean (/ real; absolute for +-X rows) | rooms below the real |" % len(sims),
                 "|---|---|---|---|---|---|---|---|"]
    else:
        lines = ["| statistic | real | sim | sim / real | within |", "|---|---|---|---|---|"]
    report, bad = [], []
    for i, (name, rv, kind) in enumerate(rows(real)):
        vals = [r[i][1] for r in per_seed]
        sv = None if any(v is None for v in vals) else sum(vals) / len(vals)
        ok = within(rv, sv, kind, a.tol)
        # The mean's standard error over the rooms: a row out by less than two of it may be the draw of
        # rooms, not the scene (seeds 1-8 and 9-16 of preset euroc: 34 and 31 of 44 within). Clearly out
        # (True or False) only where there are a mean, a standard error and a bound; else None.
        se, clear = None, None
        lo, hi = bound(rv, kind, a.tol)
        if multi and sv is not None:
            se = (sum((v - sv) ** 2 for v in vals) / (len(vals) - 1) / len(vals)) ** 0.5
            if lo is not None:
                clear = not ok and (sv - 2 * se > hi or sv + 2 * se < lo)
        # Where the real frames fall among the single rooms: the real room is one draw too, and a real
        # figure beyond every simulated room (strictly: a tie with the lowest or highest is not beyond)
        # is what no draw of rooms explains.
        below = above = None
        if rv is not None and sv is not None:
            below, above = sum(v < rv for v in vals), sum(v > rv for v in vals)
        beyond = below is not None and len(vals) > 1 and (below == len(vals) or above == len(vals))
        checked = not a.only or any(s in name for s in a.only)
        if checked and not ok:
            bad.append(name)
        ratio = "%.2f" % (sv / rv) if rv and sv is not None else "-"
        tol = ("+-%.2f" % float(kind[4:])) if kind.startswith("abs:") else ("+-%d%%" % round(100 * a.tol))
        num = lambda v: "-" if v is None else "%.4g" % v
        verdict = "yes" if ok else ("**no**, within 2 standard errors" if clear is False else "**no**")
        row = "| %s | %s | %s | %s | %s %s |" % (name, num(rv), num(sv), ratio, verdict, tol)
        if multi:
            row += " %s |" % ("-" if sv is None else "%s to %s" % (num(min(vals)), num(max(vals))))
            row += " %s |" % ("-" if se is None else (("%.3f" % se) if kind.startswith("abs:") or not rv else "%.2f" % (se / abs(rv))))
            ties = 0 if below is None else len(vals) - below - above
            row += " %s |" % ("-" if below is None else "%d%s of %d" % (below, " (+%d equal)" % ties if ties else "", len(vals)))
        lines.append(row)
        report.append({"statistic": name, "real": rv, "sim": sv, "within": ok, "clearly_out": clear, "bound": tol, "bound_lo": lo, "bound_hi": hi,
                       "sim_per_seed": vals, "standard_error": se, "rooms_below_real": below, "rooms_above_real": above,
                       "beyond_every_room": beyond})
    sim_desc = a.sim if not multi else "%s_seed{%s}" % (a.sim, ",".join(seeds))
    real_desc = "%d frames" % real["frames"] if not real_start else "%d frames from frame %d" % (real["frames"], real_start)
    text = "\n".join(lines) + "\n\n%d of %d statistics within bounds (real: %s, %s; sim: %s, %d frames%s)\n" % (
        len(report) - sum(not r["within"] for r in report), len(report), a.real, real_desc, sim_desc, sims[0]["frames"],
        " each" if multi else "")
    if multi:
        text += "%d out by more than two standard errors of the mean over the seeds; %d out with the real beyond every room\n" % (
            sum(r["clearly_out"] is True for r in report), sum(r["beyond_every_room"] and not r["within"] for r in report))
    write_report(text, {"real": a.real, "sim": folders, "seeds": [int(x) for x in seeds], "rows": report}, a.markdown, a.json)
    if a.check and bad:
        print("out of bounds: " + "; ".join(bad), file=sys.stderr)
        sys.exit(1)

if __name__ == "__main__":
    main()
