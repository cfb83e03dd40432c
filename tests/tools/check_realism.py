#!/usr/bin/env python3
"""The euroc preset against real EuRoC frames on a short span (the suite's realism check).

  check_realism.py SULVIO GT CALIB REAL_DIR OUT_DIR [--without CAUSE]

Simulates 1.5 s of V1_01 with preset euroc in four rooms (seeds 1-4; one room is one draw, and
single rooms differ a lot), runs the realism comparison of their mean against REAL_DIR (the bundled
16 real V1_01 frames at 5 Hz: per-image statistics, which do not depend on the frame rate, and the
KLT residual, which does, but the MAV is at rest in both spans) and requires, each bound failing when
its cause is switched off (--without, checked once each):
  - auto-exposure: each camera's mean within 20% of the real one's;
  - lights: each camera at least 3.5% saturated pixels (real: 11%; bright plain surfaces and the
    vehicle's rim saturate too);
  - plain surfaces: each camera's share of pixels with gradient below 4 DN/px within 20%;
  - sensor noise: the median KLT residual within 30%;
  - the room around the whole trajectory, its walls 1-1.5 m beyond it: the stereo matches' depth
    along cam0's axis, median and 90th percentile, within 20% of the real ones (real 2.21 and
    2.75 m; here 2.24 and 2.66; 3.83 and 5.93 without, in a room around the MAV at rest, measured
    before the stereo high-pass);
  - the vehicle's body in view: stereo failures of the kind "KLT lost or outside cam1" at least 60%
    of the real ones (real 12.0 per frame, 16.2 here, 1.6 without the body: cam1 cannot see what it
    hides; before the frontend's stereo high-pass 22.4 and 25.5, before its neighbour guess 21.8
    and 25.6, 9.4 without the body; 19.8 and 5.5 in the room of format_version 6);
  - the pixel's area (edge supersampling, anisotropic texture filtering): at most 1.7 tracks per
    frame lost in the reference-patch alignment (the 95 real frames at 20 Hz: 0.65; here 0.89, 1.37
    before the stereo high-pass and 2.11 then with one ray per pixel; 1.06 and 3.1 in the room of format_version 6). Simulated at 20 Hz,
    this bound is absolute, not against REAL_DIR;
  - the markings (tape, posters, a checkerboard on the plain surfaces): the detector score's 90th
    percentile at least 0.35 of the real one (real 786; here 519; before the stereo high-pass 778
    and 488, 93 without the markings);
  - the auto-exposure's steps (whole rows, every 3rd frame): at least one frame-to-frame brightness
    step of 0.6% or more over the four rooms and both cameras (here 14; 0 with a continuous
    exposure; the real 73 frames of the realism table: 2 in cam0, 5 in cam1). Absolute too: REAL_DIR
    at 5 Hz holds other frame pairs;
  - the brightness jitter: each camera's frame-to-frame brightness change (steps left out) has a
    std of at least 0.05% (here 0.09% and 0.17%, the real frames at 20 Hz 0.09% and 0.17%; 0.01%
    without the jitter);
  - the vehicle body's flicker (the part of the body cam1 sees): cam1's at least 0.13% (here 0.17%,
    0.11% without the flicker: the light's and the camera's own jitter alone);
  - the cameras' vignetting centres (cam1's displaced): cam1's brightness over cam0's at the stereo
    matches rises from left to right by at least 0.6 of the real slope and falls from top to bottom
    by at least 0.7 of it (real 0.066 and -0.053 per image width; here 0.065 and -0.065, 0.031 and
    -0.028 with both centred).
And the table's noise columns, recomputed from the rooms' values: each mean's standard error, the
rooms below the real figure, and no row called clearly out within its bound or 2 standard errors of it.
"""
import json, os, subprocess, sys

def main():
    sulvio, gt, calib, real, out = sys.argv[1:6]
    without = sys.argv[7:] if len(sys.argv) > 6 and sys.argv[6] == "--without" else []
    here = os.path.dirname(os.path.abspath(__file__))
    tool = os.path.join(here, "..", "..", "tools", "realism", "realism.py")
    os.makedirs(out, exist_ok=True)
    sim = os.path.join(out, "sim")
    cmd = [sys.executable, tool, sulvio, "--real", real, "--sim", sim, "--simulate", gt, calib, "--seconds", "1.5", "--seed", "1,2,3,4",
           "--json", os.path.join(out, "realism.json"), "--markdown", os.path.join(out, "realism.md")]
    if without:
        cmd += ["--without"] + without
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    print(r.stdout)
    if r.returncode != 0:
        sys.exit("realism.py failed")
    rows = {x["statistic"]: x for x in json.load(open(os.path.join(out, "realism.json")))["rows"]}
    failures = []
    num = lambda v: "-" if v is None else "%.4g" % v
    def ratio_within(name, tol):
        x = rows[name]
        if x["sim"] is None or not x["real"] or not abs(x["sim"] / x["real"] - 1.0) <= tol:
            failures.append("%s: sim %s, real %s (bound +-%d%%)" % (name, num(x["sim"]), num(x["real"]), round(100 * tol)))
    for cam in ("cam0", "cam1"):
        ratio_within(cam + " image mean, DN", 0.2)
        ratio_within(cam + " gradient below 4 DN/px", 0.2)
        sat = rows[cam + " saturated share (>= 250 DN)"]["sim"]
        if sat is None or not sat >= 0.035:
            failures.append("%s saturated share %s, below 0.035" % (cam, num(sat)))
    ratio_within("KLT residual, DN, median", 0.3)
    lost = rows["stereo failures per frame: KLT lost"]
    if lost["sim"] is None or not lost["real"] or not lost["sim"] >= 0.6 * lost["real"]:
        failures.append("stereo failures per frame: KLT lost: sim %s, below 0.6 x the real %s" % (num(lost["sim"]), num(lost["real"])))
    align = rows["temporal losses per frame: reference alignment"]["sim"]
    if align is None or not align <= 1.7:
        failures.append("temporal losses per frame: reference alignment %s, above 1.7 (real frames at 20 Hz: 0.65)" % num(align))
    for q in ("median", "90th percentile"):
        ratio_within("stereo depth along cam0's axis, m, " + q, 0.2)
    strong = rows["detector score, 90th percentile"]
    if strong["sim"] is None or not strong["real"] or not strong["sim"] >= 0.35 * strong["real"]:
        failures.append("detector score, 90th percentile: sim %s, below 0.35 x the real %s" % (num(strong["sim"]), num(strong["real"])))
    tilt = rows["cam1 / cam0 brightness, log, slope left to right per width"]
    if tilt["sim"] is None or not tilt["real"] or not tilt["sim"] >= 0.6 * tilt["real"]:
        failures.append("cam1 / cam0 brightness slope left to right: sim %s, below 0.6 x the real %s" % (num(tilt["sim"]), num(tilt["real"])))
    fall = rows["cam1 / cam0 brightness, log, slope top to bottom per width"]
    if fall["sim"] is None or not fall["real"] or not fall["real"] < 0 or not fall["sim"] <= 0.7 * fall["real"]:
        failures.append("cam1 / cam0 brightness slope top to bottom: sim %s, not below 0.7 x the real %s" % (num(fall["sim"]), num(fall["real"])))
    steps = [rows[cam + " exposure steps (>= 0.6%) per 100 frames"]["sim"] for cam in ("cam0", "cam1")]
    if any(x is None for x in steps) or not sum(steps) > 0:
        failures.append("no exposure step (>= 0.6%%) in either camera over the four rooms (per 100 frames: %s)" % ", ".join(map(num, steps)))
    for cam, least in (("cam0", 0.05), ("cam1", 0.13)):
        jit = rows[cam + " frame-to-frame brightness change (no step), std %"]["sim"]
        if jit is None or not jit >= least:
            failures.append("%s frame-to-frame brightness change std %s%%, below %g%%" % (cam, num(jit), least))
    # The table's noise columns, recomputed from the per-room values: the mean's standard error, the
    # rooms below the real figure, and "clearly out" only where the mean +-2 standard errors misses the bound.
    for name, x in rows.items():
        v, rv = x["sim_per_seed"], x["real"]
        if x["sim"] is None or rv is None:
            continue
        m = sum(v) / len(v)
        se = (sum((y - m) ** 2 for y in v) / (len(v) - 1) / len(v)) ** 0.5
        if x["standard_error"] is None or abs(x["standard_error"] - se) > 1e-9 * max(1.0, abs(se)):
            failures.append("%s: standard error %s, recomputed %s" % (name, num(x["standard_error"]), num(se)))
        below, above = sum(y < rv for y in v), sum(y > rv for y in v)
        if (x["rooms_below_real"], x["rooms_above_real"]) != (below, above):
            failures.append("%s: %s / %s rooms below / above the real, recomputed %d / %d" % (name, x["rooms_below_real"], x["rooms_above_real"], below, above))
        if x["beyond_every_room"] != (below == len(v) or above == len(v)):
            failures.append("%s: beyond every room %s, recomputed otherwise" % (name, x["beyond_every_room"]))
        # The bound recomputed from the real figure: +-20% of it, or +-X for the track shares.
        tol = float(x["bound"][2:-1]) / 100 if x["bound"].endswith("%") else float(x["bound"][2:])
        if x["bound"].endswith("%") and rv == 0:  # no interval for a ratio to 0: nothing called clearly out
            if x["bound_lo"] is not None or x["clearly_out"] is not None:
                failures.append("%s: real figure %s, yet a bound or a verdict of clearly out" % (name, num(rv)))
            continue
        lo, hi = tuple(sorted((rv * (1 - tol), rv * (1 + tol)))) if x["bound"].endswith("%") else (rv - tol, rv + tol)  # a negative real figure too
        if x["bound_lo"] is None or abs(x["bound_lo"] - lo) > 1e-9 * max(1.0, abs(lo)) or abs(x["bound_hi"] - hi) > 1e-9 * max(1.0, abs(hi)):
            failures.append("%s: bound %s to %s, recomputed %s to %s" % (name, num(x["bound_lo"]), num(x["bound_hi"]), num(lo), num(hi)))
            continue
        clear = not x["within"] and (m - 2 * se > hi or m + 2 * se < lo)
        if x["clearly_out"] is not clear:
            failures.append("%s: clearly out %s, recomputed %s" % (name, x["clearly_out"], clear))
    if failures:
        print("FAILED:\n  " + "\n  ".join(failures))
        sys.exit(1)
    print("realism bounds hold")

if __name__ == "__main__":
    main()
