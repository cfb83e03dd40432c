#!/usr/bin/env python3
"""tools/realism/gain_probe.py on the bundled real V1_01 frames (5 Hz): a step of gain 1 (frame 8 a
noise-free copy of frame 7) costs no track, the real cam0 step of -1.9% costs tens of them (40, 26 by
the KLT checks, measured), the folder is left as it was, and a folder that is not there is an error."""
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


before = digest(folder)
with tempfile.TemporaryDirectory() as tmp:
    out = os.path.join(tmp, "probe.json")
    subprocess.run([sys.executable, tool, sulvio, "--folder", "real=" + folder, "--at", "8", "--gain", "1.0", "0.981", "--json", out], check=True)
    rows = json.load(open(out))
    bad = subprocess.run([sys.executable, tool, sulvio, "--folder", "x=" + os.path.join(tmp, "nothing")], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
assert digest(folder) == before, "the probe changed its input folder"
same, step = rows
print(same, step)
assert same["gain"] == 1.0 and same["lost"] == 0, same
assert step["lost"] >= 20 and step["lost_klt"] >= 10, step
assert step["lost"] == step["lost_klt"] + step["lost_refinement"] + step["lost_ransac"], step
assert bad.returncode != 0 and "not an EuRoC folder" in bad.stdout, bad.stdout
print("ok")
