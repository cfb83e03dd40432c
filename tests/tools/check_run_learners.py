#!/usr/bin/env python3
"""`sulvio run --learner NAME` for the paper's learners, ours and the oracle on a simulated folder, with
--truth-calibration: each run finishes, keeps the trajectory within the bound, and writes the
calibration of what the learner claimed against the simulator's truth. The claims it must show:
uniform at 1 px is underconfident on this data (nearly every true error inside its 95% bound, median
NEES far below chi^2(2)'s 1.386); the oracle, which knows the true error variances, is closer to the
ideal; the options reach the learner; --debug-images writes the ellipse pictures; the oracle refuses a real
folder."""
import json, os, subprocess, sys, tempfile

sulvio, folder, real = sys.argv[1], sys.argv[2], sys.argv[3]


def run(out, *extra):
    r = subprocess.run([sulvio, "run", folder, "--deterministic", "--no-progress", "--truth-calibration", "--out", out, *extra],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-1500:]
    return json.load(open(os.path.join(out, "summary.json"))), r.stdout


with tempfile.TemporaryDirectory() as tmp:
    res = {}
    for name, extra in [("uniform", []), ("geometric", []), ("multiview", ["--learner-option", "lambda=0.5"]), ("quality", []), ("oracle", [])]:
        j, out = run(os.path.join(tmp, name), "--learner", name, *extra)
        print(name, json.dumps(j["calibration"]["window_observations"]), j["eval"]["ate_se3_rmse_m"])
        assert j["learner"] == name and j["restarts"] == 0, j
        assert j["eval"]["ate_se3_rmse_m"] < 0.02, (name, j["eval"])
        c = j["calibration"]
        for k in ["window_observations", "tracking_observations", "landmarks"]:
            assert c[k]["count"] > 100, (name, k, c[k])
        assert len(c["window_by_claimed_sigma"]) >= 1
        assert 0.0 < j["timing_ms"]["share"]["learner"] < 0.5, j["timing_ms"]["share"]
        res[name] = c
    cfg = open(os.path.join(tmp, "multiview", "config.yaml")).read()
    assert "lambda: 0.5" in cfg, cfg
    u, o = res["uniform"]["window_observations"], res["oracle"]["window_observations"]
    assert u["within_95"] > 0.97 and u["median_nees"] < 0.7, u
    assert abs(o["median_nees"] - 1.386) < abs(u["median_nees"] - 1.386), (o, u)

    # The ellipse pictures: colour PNGs of cam0's size, one every N-th tracked frame.
    dbg = os.path.join(tmp, "dbg")
    r = subprocess.run([sulvio, "run", folder, "--deterministic", "--no-progress", "--learner", "geometric", "--debug-images", dbg, "--debug-every", "20",
                        "--out", os.path.join(tmp, "g2")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-800:]
    pngs = sorted(os.listdir(dbg))
    assert len(pngs) >= 3, pngs
    head = open(os.path.join(dbg, pngs[0]), "rb").read(32)
    width, height, colour_type = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big"), head[25]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and (width, height) == (752, 480) and colour_type == 2, (width, height, colour_type)

    # The oracle needs the truth; a bad option is named.
    r = subprocess.run([sulvio, "run", real, "--learner", "oracle", "--out", os.path.join(tmp, "x")], capture_output=True, text=True)
    assert r.returncode != 0 and "truth" in r.stderr, r.stderr[-500:]
    r = subprocess.run([sulvio, "run", folder, "--learner", "multiview", "--learner-option", "min_observations=1", "--out", os.path.join(tmp, "y")],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "min_observations" in r.stderr, r.stderr[-500:]
print("ok")
