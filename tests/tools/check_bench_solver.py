#!/usr/bin/env python3
"""Runs `sulvio bench-solver --iterations 3 [extra args]` on a BAL file and checks the JSON: the documented keys,
exactly 3 iterations for every solver, identical initial cost, and final costs within 1e-6 relative.
Speed is not checked here (benchmarks print figures; tests do not time)."""
import json
import subprocess
import sys
import tempfile

sulvio, bal, extra = sys.argv[1], sys.argv[2], sys.argv[3:]
with tempfile.NamedTemporaryFile(suffix=".json") as tmp:
    subprocess.run([sulvio, "-q", "bench-solver", "--bal", bal, "--iterations", "3", "--json", tmp.name] + extra,
                   check=True, stdout=subprocess.DEVNULL)
    doc = json.load(open(tmp.name))
errors = []
for k in ["cameras", "points", "observations"]:
    if k not in doc["problem"]:
        errors.append("problem." + k + " missing")
runs = {r["solver"]: r for r in doc["runs"]}
if set(runs) != {"sulvio", "ceres_autodiff", "ceres_analytic"}:
    errors.append("solvers: %s" % sorted(runs))
for name, r in runs.items():
    for k in ["solver", "threads", "iterations", "initial_cost", "final_cost", "total_s", "per_iteration_s", "phases"]:
        if k not in r:
            errors.append("%s: %s missing" % (name, k))
    if r.get("iterations") != 3:
        errors.append("%s ran %s iterations" % (name, r.get("iterations")))
ref = runs.get("ceres_autodiff")
s = runs.get("sulvio")
if ref and s:
    if abs(s["initial_cost"] - ref["initial_cost"]) > 1e-9 * ref["initial_cost"]:
        errors.append("initial costs differ: %r vs %r" % (s["initial_cost"], ref["initial_cost"]))
    for name in ["ceres_autodiff", "ceres_analytic"]:
        rel = abs(s["final_cost"] - runs[name]["final_cost"]) / runs[name]["final_cost"]
        print("final cost sulvio %.12g vs %s %.12g: relative %.2e" % (s["final_cost"], name, runs[name]["final_cost"], rel))
        if rel > 1e-6:
            errors.append("final cost differs from %s by %.2e" % (name, rel))
print("\n".join(errors) if errors else "ok")
sys.exit(1 if errors else 0)
