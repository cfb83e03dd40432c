#!/usr/bin/env python3
"""`sulvio run --record-windows` on a short simulated sequence, then `sulvio bench-solver --window` on
what it recorded: sulvio and Ceres (SPARSE_SCHUR and DENSE_SCHUR) start from the same cost on every
window and end within 1e-6 relative after the same iterations; the summary counts the files."""
import glob
import json
import os
import subprocess
import sys
import tempfile

sulvio, sim = sys.argv[1], sys.argv[2]
errors = []
with tempfile.TemporaryDirectory() as tmp:
    rec = os.path.join(tmp, "windows")
    subprocess.run([sulvio, "-q", "run", sim, "--deterministic", "--no-progress", "--out", os.path.join(tmp, "run"),
                    "--record-windows", rec, "--record-every", "2"], check=True, stdout=subprocess.DEVNULL)
    files = sorted(glob.glob(os.path.join(rec, "window_*.txt")))
    summary = json.load(open(os.path.join(tmp, "run", "summary.json")))
    if summary["recorded_windows"]["count"] != len(files) or len(files) < 2:
        errors.append("summary says %d windows, %d files" % (summary["recorded_windows"]["count"], len(files)))
    if [f for f in os.listdir(rec) if not (f.startswith("window_") and f.endswith(".txt"))]:
        errors.append("files other than the windows left (temporaries?): %r" % os.listdir(rec))
    for f in files:
        if open(f).readline() != "sulvio-window 1\n":
            errors.append("%s: bad first line" % f)
    out = os.path.join(tmp, "bench.json")
    subprocess.run([sulvio, "-q", "bench-solver", "--window"] + files[:3] + ["--iterations", "5", "--repeat", "1", "--json", out],
                   check=True, stdout=subprocess.DEVNULL)
    bench = json.load(open(out))
for w in bench["windows"]:
    runs = {r["solver"]: r for r in w["runs"]}
    s = runs["sulvio"]
    name = os.path.basename(w["window"])
    if w["problem"]["observations"] < 100 or w["problem"]["keyframes"] < 10:
        errors.append("%s: a small window %r" % (name, w["problem"]))
    for c in ("ceres_sparse_schur", "ceres_dense_schur"):
        r = runs[c]
        if s["iterations"] != 5 or r["iterations"] != 5:
            errors.append("%s: iterations %d / %d (%s)" % (name, s["iterations"], r["iterations"], c))
        if abs(s["initial_cost"] - r["initial_cost"]) > 1e-9 * r["initial_cost"]:
            errors.append("%s: initial cost %r vs %r (%s)" % (name, s["initial_cost"], r["initial_cost"], c))
        rel = abs(s["final_cost"] - r["final_cost"]) / r["final_cost"]
        print("%s: %d observations, final cost sulvio %.12g %s %.12g, relative %.2e" % (name, w["problem"]["observations"],
              s["final_cost"], c, r["final_cost"], rel))
        if rel > 1e-6:
            errors.append("%s: final costs differ by %.2e (%s)" % (name, rel, c))
print("\n".join(errors) if errors else "ok")
sys.exit(1 if errors else 0)
