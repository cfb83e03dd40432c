#!/usr/bin/env python3
"""`sulvio run` as a user runs it: on a simulated folder twice in --deterministic mode (the outputs are
byte-identical: trajectory, keyframes, the per-frame status columns), the documented files and summary
keys, the evaluation against the folder's ground truth; then interrupted by SIGINT mid-run (exit 130,
every file complete up to the frame where it stopped, summary written); then with a corrupt image in
the middle (a warning naming the file and its data.csv line, the run goes on)."""
import csv, json, os, shutil, signal, subprocess, sys, tempfile, time

sulvio, folder = sys.argv[1], sys.argv[2]


def run(out, *extra):
    return subprocess.run([sulvio, "run", folder, "--deterministic", "--out", out, *extra], check=True, capture_output=True, text=True)


def status_columns(path):
    with open(path) as f:
        return [(r["index"], r["t_ns"], r["status"], r["features"], r["stereo"], r["matched"], r["inliers"], r["keyframe"]) for r in csv.DictReader(f)]


with tempfile.TemporaryDirectory() as tmp:
    a, b = os.path.join(tmp, "a"), os.path.join(tmp, "b")
    res = run(a)
    print(res.stdout)
    run(b)
    for name in ["trajectory.txt", "keyframes.txt", "config.yaml"]:
        assert open(os.path.join(a, name), "rb").read() == open(os.path.join(b, name), "rb").read(), f"{name} differs between two deterministic runs"
    assert status_columns(os.path.join(a, "frames.csv")) == status_columns(os.path.join(b, "frames.csv")), "frames.csv status differs"
    j = json.load(open(os.path.join(a, "summary.json")))
    for key in ["frames", "wall_s", "frames_per_s", "keyframes", "initialized_at_ns", "restarts", "timing_ms", "eval", "window_nees"]:
        assert key in j, f"summary.json lacks {key}"
    for key in ["ate_se3_rmse_m", "ate_posyaw_rmse_m", "f2f_trans_rmse_cm", "f2f_rot_rmse_deg", "rpe_1m_trans_rmse_m"]:
        assert key in j["eval"], f"summary.json eval lacks {key}"
    frames = sum(1 for l in open(os.path.join(folder, "mav0", "cam0", "data.csv")) if not l.startswith("#"))
    assert j["frames"] == frames, (j["frames"], frames)
    assert j["restarts"] == 0 and j["initialized_at_ns"] > 0, j
    assert j["eval"]["ate_se3_rmse_m"] < 0.02, j["eval"]
    lines = [l for l in open(os.path.join(a, "trajectory.txt")) if not l.startswith("#")]
    assert len(lines) >= frames - 25, len(lines)
    for l in lines:  # TUM, nanosecond stamps
        s, ns = l.split()[0].split(".")
        assert len(ns) == 9 and len(l.split()) == 8, l
    assert "ATE se3" in res.stdout and "window consistency" in res.stdout

    # Ctrl-C: stops after the current frame, writes everything.
    c = os.path.join(tmp, "c")
    p = subprocess.Popen([sulvio, "run", folder, "--deterministic", "--out", c], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    traj = os.path.join(c, "trajectory.txt")
    deadline = time.time() + 60
    while time.time() < deadline and (not os.path.exists(traj) or sum(1 for _ in open(traj)) < 10):
        time.sleep(0.02)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, (p.returncode, err[-500:])
    jc = json.load(open(os.path.join(c, "summary.json")))
    assert jc["interrupted"] and jc["frames"] < frames, jc["frames"]
    part = [l for l in open(traj) if not l.startswith("#")]
    assert all(len(l.split()) == 8 and l.endswith("\n") for l in part)
    full = lines[: len(part)]
    assert part == full, "an interrupted run wrote something else than the full run up to there"

    # A corrupt image in the middle of cam1.
    bad = os.path.join(tmp, "bad")
    shutil.copytree(folder, bad, symlinks=True)
    rows = [l for l in open(os.path.join(bad, "mav0", "cam1", "data.csv")) if not l.startswith("#")]
    victim = rows[len(rows) // 2].strip().split(",")[1]
    with open(os.path.join(bad, "mav0", "cam1", "data", victim), "r+b") as f:
        f.seek(100)
        f.write(b"\x00" * 64)
    d = os.path.join(tmp, "d")
    r = subprocess.run([sulvio, "run", bad, "--deterministic", "--out", d], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-800:]
    assert victim in r.stderr and "data.csv:" in r.stderr and "skipped" in r.stderr, r.stderr[-800:]
    jd = json.load(open(os.path.join(d, "summary.json")))
    assert jd["frames"] == frames and jd["frames_skipped"] == 1 and jd["restarts"] == 0, jd
    assert jd["eval"]["ate_se3_rmse_m"] < 0.02, jd["eval"]
    # Every row of frames.csv, the unreadable frame's too, has the header's fields.
    with open(os.path.join(d, "frames.csv")) as f:
        table = list(csv.reader(f))
    assert [r[2] for r in table[1:]].count("unreadable") == 1, "frames.csv has no unreadable row"
    for r in table[1:]:
        assert len(r) == len(table[0]), (table[0], r)
print("ok")
