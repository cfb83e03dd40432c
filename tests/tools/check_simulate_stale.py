#!/usr/bin/env python3
"""`sulvio simulate --if-missing` keeps a folder of the current format and refuses one rendered by an
older simulator (format_version 2, before the pixel area and the isotropic grain; 8, preset euroc's
cam1 vignetting centre before it was refitted; 9, before the vehicle body's flicker), naming its record.

  check_simulate_stale.py SULVIO SIM_DIR GT CALIB OUT_DIR

SIM_DIR: a folder written by `sulvio simulate` (the cli fixture's); it is copied, never changed.
"""
import os, shutil, subprocess, sys

def main():
    sulvio, sim, gt, calib, out = sys.argv[1:6]
    cmd = lambda folder: [sulvio, "simulate", "--trajectory", gt, "--calib", calib, "--out", folder, "--seconds", "1.5", "--if-missing"]
    failures = []
    for name, version in (("current", None), ("stale", 2), ("stale8", 8), ("stale9", 9)):
        folder = os.path.join(out, name)
        shutil.rmtree(folder, ignore_errors=True)
        shutil.copytree(os.path.join(sim, "mav0"), os.path.join(folder, "mav0"))
        record = os.path.join(folder, "mav0", "sim", "scene.yaml")
        if version is not None:
            text = open(record).read()
            lines = [l for l in text.splitlines() if l.startswith("format_version:")]
            if len(lines) != 1:
                sys.exit("no format_version line in " + record)
            open(record, "w").write(text.replace(lines[0], "format_version: %d" % version, 1))
        r = subprocess.run(cmd(folder), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        print("== %s: exit %d\n%s" % (name, r.returncode, r.stdout))
        if version is None and (r.returncode != 0 or "kept (--if-missing)" not in r.stdout):
            failures.append("a folder of the current format was not kept")
        if version is not None and (r.returncode == 0 or "scene.yaml" not in r.stdout or "format_version %d was rendered by an older simulator" % version not in r.stdout):
            failures.append("a format_version %d folder was not refused with its record named" % version)
    if failures:
        sys.exit("FAILED: " + "; ".join(failures))
    print("--if-missing: current kept, stale refused")

if __name__ == "__main__":
    main()
