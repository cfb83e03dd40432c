#!/usr/bin/env python3
"""How many tracks a pure exposure step kills: the same probe on real and simulated EuRoC folders.

  gain_probe.py SULVIO --folder NAME=DIR[@START] [...] [--at K] [--gain G ...] [--no-temporal-gain]
                [--json OUT] [--markdown OUT]

Without the frontend's exposure compensation, the real V1_01 frames lost 40 tracks at cam0's exposure
step of -1.86% (frame 68) and 21 at its step back; the simulated steps kill fewer, and whether a room steps at all is a lottery of where its exposure
sits on the grid of steps. This probe takes the lottery out: for each folder, stereo pair START + K
(the pairs as `sulvio` makes them: the stamps that both cameras' data.csv list) is replaced, in both
cameras, by pair START + K - 1 times G (rounded, clipped at 255: no new noise, no motion), and
`sulvio track --gyro zero-bias` runs from START to that pair, once with G and once with 1. The
difference of their temporal losses is what the step alone did, by check (KLT or forward-backward,
alignment with the reference patch, RANSAC). START is where the folder's span starts (the realism
table's: 22 for the real V1_01 frames, 0 for a simulated span); K defaults to 36, the middle of its
73 frames. The folder itself is not modified: the probe works on a copy made of symbolic links but for
the two replaced images.

Since 2026-12-24 the frontend compensates an exposure change between frames before its temporal KLT,
and such a step costs the real frames no track (0 of 200 at -1.9%). --no-temporal-gain runs `sulvio
track --no-temporal-gain`: the scene's own fragility, what the probe measured before (the real frames:
39 tracks at a -1.9% step, docs/benchmarks/gain_probe_V1_01.md).
"""
import argparse, os, sys, tempfile

import numpy as np
from PIL import Image

from realism import folder_spec, stereo_pairs, track, write_report  # this script's folder is on the path


def link_copy(folder, work):
    """A copy of folder made of symbolic links, in work."""
    copy = os.path.join(work, "copy")
    for root, dirs, files in os.walk(folder, followlinks=True):
        rel = os.path.relpath(root, folder)
        os.makedirs(os.path.join(copy, rel), exist_ok=True)
        for f in files:
            os.symlink(os.path.abspath(os.path.join(root, f)), os.path.join(copy, rel, f))
    return copy


def set_step(folder, copy, pairs, at, gain):
    """In the copy, stereo pair `at` becomes pair at - 1 times gain, in both cameras."""
    for prev_path, path in zip(pairs[at - 1], pairs[at]):
        try:
            prev = np.asarray(Image.open(prev_path), dtype=np.float64)
        except OSError as e:
            sys.exit("%s: not readable as an image (%s)" % (prev_path, e))
        out = os.path.join(copy, os.path.relpath(path, folder))
        os.remove(out)  # the link (first time) or the last gain's image: writing through a link would change the source
        Image.fromarray(np.clip(prev * gain + 0.5, 0, 255).astype(np.uint8)).save(out, format="PNG")


def losses(sulvio, folder, start, frames, out_json, extra=()):
    j = track(sulvio, folder, out_json, frames, start, extra)  # on the probe's copy: its error names the copy
    n = j["frames"]
    return {k: v * n for k, v in j["temporal_losses_per_frame"].items()}, j["mean_features"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sulvio")
    ap.add_argument("--folder", action="append", required=True, help="NAME=DIR[@START] (repeatable)")
    ap.add_argument("--at", type=int, default=36, help="frames after START of the replaced frame")
    ap.add_argument("--gain", type=float, nargs="+", default=[0.981], help="the step (0.981: the real cam0 step of -1.9%%)")
    ap.add_argument("--no-temporal-gain", action="store_true", help="track without the frontend's exposure compensation")
    ap.add_argument("--json")
    ap.add_argument("--markdown")
    a = ap.parse_args()
    extra = ["--no-temporal-gain"] if a.no_temporal_gain else []
    for g in a.gain:
        if not 0.5 <= g <= 2.0:
            ap.error("--gain %g: a factor in [0.5, 2]" % g)
    if a.at < 1:
        ap.error("--at must be at least 1")
    results = []
    for spec in a.folder:
        name, path, start = folder_spec(spec)
        pairs = [(c0, c1) for _, c0, c1 in stereo_pairs(path)]
        if start + a.at >= len(pairs):
            sys.exit("%s: stereo pair %d (START %d + %d) is not among its %d pairs" % (path, start + a.at, start, a.at, len(pairs)))
        with tempfile.TemporaryDirectory(prefix="gain_probe_") as work:
            copy = link_copy(path, work)
            out = os.path.join(work, "track.json")
            set_step(path, copy, pairs, start + a.at, 1.0)
            base, features = losses(a.sulvio, copy, start, a.at + 1, out, extra)
            for g in a.gain:
                set_step(path, copy, pairs, start + a.at, g)
                lost, _ = losses(a.sulvio, copy, start, a.at + 1, out, extra)
                d = {k: round(lost[k] - base[k]) for k in lost}
                results.append({"folder": name, "path": path, "start": start, "at": a.at, "gain": g, "temporal_gain": not a.no_temporal_gain,
                                "features": features,
                                "lost_klt": d["klt"], "lost_refinement": d["refinement"], "lost_ransac": d["ransac"],
                                "lost": d["klt"] + d["refinement"] + d["ransac"]})
    lines = ["| folder | step | tracks lost at the step | of them: KLT or forward-backward | reference alignment | RANSAC |", "|---|---|---|---|---|---|"]
    for r in results:
        lines.append("| %s | %+.1f%% | %d | %d | %d | %d |" % (r["folder"], 100 * (r["gain"] - 1), r["lost"], r["lost_klt"], r["lost_refinement"], r["lost_ransac"]))
    write_report("\n".join(lines) + "\n", results, a.markdown, a.json)


if __name__ == "__main__":
    main()
