#!/usr/bin/env python3
"""tools/realism/gain_probe.py on the bundled real V1_01 frames (5 Hz): without the frontend's exposure
compensation (--no-temporal-gain) the real cam0 step of -1.9% costs tens of tracks (34, 22 by the KLT
checks, measured from pair 1), a step of -10% more (142); with it, the -1.9% step costs none (0) and
the KLT checks lose none at -10% either; the folder is left as it was, and a folder that is not there or
a pair beyond its end is an error that names it."""
import hashlib, json, os, subprocess, sys, tempfile

sulvio, folder = sys.argv[1], sys.argv[2]
here = os.path.dirname(os.path.abspath(__file__))
tool = os.path.join(here, "..", "..", "tools", "realism", "gain_probe.py")


def digest(d):
    h = hashlib.sha256()
    for root, _, files in sorted(os.walk(d)):
        for f in sorted(files):
            with open(os.path.join(root, f), "rb") as fh:
                h.update(f.encode() + fh.read())
    return h.hexdigest()


def fails(args, text):
    r = subprocess.run([sys.executable, tool, sulvio] + args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert r.returncode != 0 and text in r.stdout, (args, r.stdout)


before = digest(folder)
with tempfile.TemporaryDirectory() as tmp:
    out = os.path.join(tmp, "probe.json")
    probe = [sys.executable, tool, sulvio, "--folder", "real=" + folder + "@1", "--at", "7", "--gain", "0.981", "0.9", "--json", out]
    subprocess.run(probe + ["--no-temporal-gain"], check=True)
    rows = json.load(open(out))
    subprocess.run(probe, check=True)
    compensated = json.load(open(out))
    fails(["--folder", "x=" + os.path.join(tmp, "nothing")], "not an EuRoC folder")
    fails(["--folder", "real=" + folder + "@10", "--at", "8"], "is not among its 16 pairs")
assert digest(folder) == before, "the probe changed its input folder"
step, big = rows
print(step, big)
assert step["start"] == 1 and step["at"] == 7, step
assert step["lost"] >= 20 and step["lost_klt"] >= 10, step
assert big["lost"] > step["lost"] + 50, big
c_step, c_big = compensated
print(c_step, c_big)
assert c_step["temporal_gain"] and not step["temporal_gain"], (c_step, step)
assert c_step["lost"] <= 3 and c_big["lost_klt"] <= 3, (c_step, c_big)
print("ok")
