#!/usr/bin/env python3
"""Run `sulvio track` on a simulated folder and check its JSON summary: the documented keys exist and
the figures against the truth are those of a working tracker."""
import json, subprocess, sys, tempfile, os

sulvio, folder = sys.argv[1], sys.argv[2]
with tempfile.TemporaryDirectory() as tmp:
    out = os.path.join(tmp, "track.json")
    subprocess.run([sulvio, "-q", "track", folder, "--no-per-frame", "--json", out], check=True)
    j = json.load(open(out))
for key in ["frames", "mean_stereo_matches", "ms_per_frame_median", "median_track_error_px", "outlier_fraction",
            "median_disparity_error_px", "step_outlier_fraction", "track_length_histogram"]:
    assert key in j, f"missing key {key}"
print(json.dumps(j, indent=1))
assert j["frames"] == 31, j["frames"]
assert j["mean_stereo_matches"] > 100, j["mean_stereo_matches"]
assert j["median_track_error_px"] < 0.6, j["median_track_error_px"]
assert j["median_disparity_error_px"] < 0.4, j["median_disparity_error_px"]
assert j["step_outlier_fraction"] < 0.05, j["step_outlier_fraction"]
print("ok")
