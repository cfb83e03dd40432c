#!/usr/bin/env python3
"""tools/realism/stereo_failures.py on the bundled real V1_01 frames (5 Hz, 16 pairs): the census lists
as many epipolar failures as `sulvio track` counts (the tool checks it, check by check), about 2 per
frame with the default frontend (1.12 measured, 0.12 of them on the dark tape, none at clipped pixels;
2.12 before the detector dropped straight edges, min_corner_ratio, 1.00 of them at clipped pixels: the
window's border; 7.31 before the stereo KLT ran on high-passed images, stereo_highpass_px, with 0.62 on
the tape), in classes that add up to them, the dark tape among them and the clipped ones gone; a
folder that is not there, START beyond the end and an unwritable --stereo-failures file are errors
that name them."""
import json, os, subprocess, sys, tempfile

sulvio, folder = sys.argv[1], sys.argv[2]
here = os.path.dirname(os.path.abspath(__file__))
tool = os.path.join(here, "..", "..", "tools", "realism", "stereo_failures.py")


def fails(cmd, text):
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert r.returncode != 0 and text in r.stdout, (cmd, r.stdout)


with tempfile.TemporaryDirectory() as tmp:
    out = os.path.join(tmp, "census.json")
    subprocess.run([sys.executable, tool, sulvio, "--folder", "real=" + folder, "--frames", "0", "--json", out], check=True)
    (row,) = json.load(open(out))
    fails([sys.executable, tool, sulvio, "--folder", "x=" + os.path.join(tmp, "nothing")], "not an EuRoC folder")
    fails([sys.executable, tool, sulvio, "--folder", "real=" + folder + "@16"], "START 16 is beyond its 16 stereo pairs")
    bad = os.path.join(tmp, "no", "such", "dir", "f.csv")
    fails([sulvio, "track", folder, "--no-per-frame", "--stereo-failures", bad], bad + ": cannot be written")
print(row)
assert row["frames"] == 16, row
assert 1.0 <= row["epipolar_per_frame"] <= 4.0, row
parts = row["clipped_per_frame"] + row["dark_per_frame"] + row["elsewhere_per_frame"]
assert abs(parts - row["epipolar_per_frame"]) < 1e-9, row
assert row["clipped_one_camera_per_frame"] <= row["clipped_per_frame"], row  # 0 measured
assert row["dark_per_frame"] > 0, row
assert row["clipped_per_frame"] < 0.5, row  # 1.00 with min_corner_ratio 0: edges at the window's border
assert 3 <= row["distinct_features"] <= row["epipolar_per_frame"] * row["frames"], row
assert row["median_px"] > 1.5, row  # beyond the gate, all of them
print("ok")
