#!/usr/bin/env python3
"""tools/realism/stereo_failures.py on the bundled real V1_01 frames (5 Hz, 16 pairs): the census lists
as many epipolar failures as `sulvio track` counts (the tool checks it, check by check), about 1 per
frame with the default frontend (1.12 measured, 0.12 of them on the dark tape, none at clipped pixels),
2.12 with the detector's edge test off (`--track-option=--min-corner-ratio=0`: 1.00 of them at clipped
pixels, straight edges along the window's border; 7.31 before the stereo KLT ran on high-passed images,
stereo_highpass_px, with 0.62 on the tape), in classes that add up to them, with the real frames' causes
present (the dark tape; clipped pixels with the edge test off); a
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
    edges = os.path.join(tmp, "census_edges.json")
    subprocess.run([sys.executable, tool, sulvio, "--folder", "real=" + folder, "--frames", "0", "--track-option=--min-corner-ratio=0", "--json", edges],
                   check=True)
    (row_edges,) = json.load(open(edges))
    fails([sys.executable, tool, sulvio, "--folder", "x=" + os.path.join(tmp, "nothing")], "not an EuRoC folder")
    fails([sys.executable, tool, sulvio, "--folder", "real=" + folder + "@16"], "START 16 is beyond its 16 stereo pairs")
    bad = os.path.join(tmp, "no", "such", "dir", "f.csv")
    fails([sulvio, "track", folder, "--no-per-frame", "--stereo-failures", bad], bad + ": cannot be written")
print(row)
print(row_edges)
assert row["frames"] == 16, row
assert 0.5 <= row["epipolar_per_frame"] <= 4.0, row
parts = row["clipped_per_frame"] + row["dark_per_frame"] + row["elsewhere_per_frame"]
assert abs(parts - row["epipolar_per_frame"]) < 1e-9, row
assert row["clipped_one_camera_per_frame"] <= row["clipped_per_frame"], row  # 0 measured
assert row["dark_per_frame"] > 0, row
assert row["clipped_per_frame"] < 0.5, row  # the edge test drops the window border's straight edges
assert row_edges["clipped_per_frame"] >= 0.5 and row_edges["epipolar_per_frame"] > row["epipolar_per_frame"], row_edges
assert 3 <= row["distinct_features"] <= row["epipolar_per_frame"] * row["frames"], row
assert row["median_px"] > 1.5, row  # beyond the gate, all of them
print("ok")
