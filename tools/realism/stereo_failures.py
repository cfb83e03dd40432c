#!/usr/bin/env python3
"""Where stereo matches fail the epipolar check: the same census on real and simulated EuRoC folders.

  stereo_failures.py SULVIO --folder NAME=DIR[@START] [...] [--frames N] [--mean-after-first]
                     [--json OUT] [--markdown OUT]

The real V1_01 frames refuse 7.5 stereo matches per frame by the epipolar check (cam1's KLT ended more
than 1.5 px off the epipolar line; 9.5 before the frontend seeded a tracked feature without a match from
its neighbours' disparity), the simulated rooms about 2.4: the one statistic of the realism table
that no variant of the scene brought within bounds. This census says which matches they are. For each
folder, `sulvio track --gyro zero-bias --stereo-failures` runs over N stereo pairs from START (the
realism table's span: START 22 and 73 pairs for the real V1_01 frames, 0 for a simulated span), and
every epipolar failure is put in one class by the 11 x 11 pixels around it:
  - clipped: a pixel at 250 DN or more in cam0's patch or in cam1's (around where its KLT ended);
    of these, "one camera only" when the other camera's patch has none;
  - dark marking: else, when 30% of cam0's patch lies below 90 DN (the floor's black tape);
  - elsewhere.
It also counts the distinct features among the failures: at rest, a feature refused once is mostly
refused again (its cam1 guess, from its neighbours' disparity or the default depth, is about the same
each time), so failures per frame are mostly a few features refused frame after frame.
"""
import argparse, csv, os, sys, tempfile

import numpy as np
from PIL import Image

from realism import folder_spec, stereo_pairs, track, write_report  # this script's folder is on the path

HALF = 5  # the patch is (2 HALF + 1)^2, the frontend's KLT window
CLIP_DN, DARK_DN, DARK_SHARE = 250, 90, 0.3


def patch(im, x, y):
    if not (np.isfinite(x) and np.isfinite(y)):
        return None
    xi, yi = int(round(x)), int(round(y))
    p = im[max(0, yi - HALF):max(0, yi + HALF + 1), max(0, xi - HALF):max(0, xi + HALF + 1)]
    return p if p.size else None


def census(sulvio, name, path, start, frames, work, extra=()):
    pairs = stereo_pairs(path)
    if start >= len(pairs):
        sys.exit("%s: START %d is beyond its %d stereo pairs" % (path, start, len(pairs)))
    out_csv = os.path.join(work, "failures.csv")
    j = track(sulvio, path, os.path.join(work, "track.json"), frames, start, ["--stereo-failures", out_csv] + list(extra))
    n = j["frames"]
    with open(out_csv) as f:
        rows = list(csv.DictReader(f))
    # The census must be the counts the summary gives, check by check.
    for check, key in (("klt_lost", "klt_lost"), ("right_to_left", "right_to_left"), ("epipolar", "epipolar"), ("depth", "depth")):
        listed = sum(1 for x in rows if x["check"] == check)
        if abs(listed - j["stereo_failures_per_frame"][key] * n) > 0.5:
            sys.exit("%s: %d %s failures listed, the summary counts %.1f" % (path, listed, check, j["stereo_failures_per_frame"][key] * n))
    by_t = {t: (c0, c1) for t, c0, c1 in pairs}
    epi = [x for x in rows if x["check"] == "epipolar"]
    counts = {"clipped": 0, "clipped_one_camera": 0, "dark": 0, "elsewhere": 0}
    cache = {}
    for x in epi:
        t = int(x["t_ns"])
        if t not in by_t:
            sys.exit("%s: sulvio track reported a frame at %d ns that is not among its stereo pairs" % (path, t))
        if t not in cache:
            cache = {t: [np.asarray(Image.open(p).convert("L")) for p in by_t[t]]}
        im0, im1 = cache[t]
        p0 = patch(im0, float(x["x0"]), float(x["y0"]))
        p1 = patch(im1, float(x["x1"]), float(x["y1"]))
        c0 = p0 is not None and (p0 >= CLIP_DN).any()
        c1 = p1 is not None and (p1 >= CLIP_DN).any()
        if c0 or c1:
            counts["clipped"] += 1
            counts["clipped_one_camera"] += c0 != c1
        elif p0 is not None and (p0 < DARK_DN).mean() >= DARK_SHARE:
            counts["dark"] += 1
        else:
            counts["elsewhere"] += 1
    dist = np.array([float(x["epipolar_px"]) for x in epi])
    ids = {x["id"] for x in epi}
    return {"folder": name, "path": path, "start": start, "frames": n, "features_per_frame": j["mean_features"],
            "epipolar_per_frame": len(epi) / n, "clipped_per_frame": counts["clipped"] / n,
            "clipped_one_camera_per_frame": counts["clipped_one_camera"] / n, "dark_per_frame": counts["dark"] / n,
            "elsewhere_per_frame": counts["elsewhere"] / n, "distinct_features": len(ids),
            "median_px": float(np.median(dist)) if len(dist) else None, "share_over_10px": float((dist > 10).mean()) if len(dist) else None}


COLUMNS = [("epipolar_per_frame", "epipolar failures per frame", "%.2f"), ("clipped_per_frame", "at clipped pixels", "%.2f"),
           ("clipped_one_camera_per_frame", "of them clipped in one camera only", "%.2f"), ("dark_per_frame", "on dark markings", "%.2f"),
           ("elsewhere_per_frame", "elsewhere", "%.2f"), ("distinct_features", "distinct features", "%.1f"),
           ("median_px", "median distance, px", "%.2f"), ("share_over_10px", "share beyond 10 px", "%.2f")]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sulvio")
    ap.add_argument("--folder", action="append", required=True, help="NAME=DIR[@START] (repeatable)")
    ap.add_argument("--frames", type=int, default=73, help="stereo pairs from START (0: to the end)")
    ap.add_argument("--mean-after-first", action="store_true", help="a last row of the table (not in --json): the mean over the folders after the first, when there are two or more")
    ap.add_argument("--track-option", action="append", default=[], metavar="OPT",
                    help="an option passed on to sulvio track, e.g. --track-option=--min-corner-ratio=0 (repeatable)")
    ap.add_argument("--json")
    ap.add_argument("--markdown")
    a = ap.parse_args()
    if a.frames < 0:
        ap.error("--frames must be 0 or more")
    results = []
    for spec in a.folder:
        name, path, start = folder_spec(spec)
        with tempfile.TemporaryDirectory(prefix="stereo_failures_") as work:
            results.append(census(a.sulvio, name, path, start, a.frames, work, a.track_option))
    table = list(results)
    if a.mean_after_first and len(results) >= 3:
        rest = results[1:]
        mean = {"folder": "mean of %s-%s" % (rest[0]["folder"], rest[-1]["folder"])}
        for k, _, _ in COLUMNS:
            v = [r[k] for r in rest if r[k] is not None]
            mean[k] = sum(v) / len(v) if v else None
        table.append(mean)
    lines = ["| folder | " + " | ".join(c[1] for c in COLUMNS) + " |", "|---" * (len(COLUMNS) + 1) + "|"]
    for r in table:
        lines.append("| %s | " % r["folder"] + " | ".join("-" if r[k] is None else fmt % r[k] for k, _, fmt in COLUMNS) + " |")
    write_report("\n".join(lines) + "\n", results, a.markdown, a.json)


if __name__ == "__main__":
    main()
