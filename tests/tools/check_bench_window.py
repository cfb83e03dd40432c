#!/usr/bin/env python3
"""Runs `sulvio bench-window --iterations 5` and checks that sulvio and Ceres, on the same VIO window
(IMU, bias random walk, priors, stereo reprojection with per-observation information), start from the
same cost and end within 1e-6 relative after the same iterations."""
import json
import subprocess
import sys
import tempfile

sulvio, calib = sys.argv[1], sys.argv[2]
with tempfile.NamedTemporaryFile(suffix=".json") as tmp:
    subprocess.run([sulvio, "-q", "bench-window", "--calib", calib, "--keyframes", "6", "--landmarks", "150",
                    "--iterations", "5", "--json", tmp.name], check=True, stdout=subprocess.DEVNULL)
    runs = {r["solver"]: r for r in json.load(open(tmp.name))["runs"]}
s, c = runs["sulvio"], runs["ceres_analytic"]
errors = []
if s["iterations"] != 5 or c["iterations"] != 5:
    errors.append("iterations %d / %d" % (s["iterations"], c["iterations"]))
if abs(s["initial_cost"] - c["initial_cost"]) > 1e-9 * c["initial_cost"]:
    errors.append("initial cost %r vs %r" % (s["initial_cost"], c["initial_cost"]))
rel = abs(s["final_cost"] - c["final_cost"]) / c["final_cost"]
print("observations %d, final cost sulvio %.12g ceres %.12g, relative %.2e" % (s["observations"], s["final_cost"], c["final_cost"], rel))
if rel > 1e-6:
    errors.append("final costs differ by %.2e" % rel)
if s["final_cost"] > 1e-2 * s["initial_cost"]:
    errors.append("no convergence: %r -> %r" % (s["initial_cost"], s["final_cost"]))
print("\n".join(errors) if errors else "ok")
sys.exit(1 if errors else 0)
