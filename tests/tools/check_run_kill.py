#!/usr/bin/env python3
"""Nothing lost when a run is stopped: `sulvio run` killed with SIGKILL at random moments (seeded, 3
times) leaves a trajectory.txt and frames.csv whose every line is complete and finite, stamps
increasing, and whose last pose is at most 1 s of frames behind the last frame it recorded; SIGINT
ends the run cleanly (exit 130, the shell's code for an interrupt, after writing everything), with summary.json marked interrupted and counting the frames that
frames.csv holds. Without a stop the same run goes to the end (the kills really interrupted it)."""
import json, math, os, random, signal, subprocess, sys, tempfile, time

sulvio, gt, calib = sys.argv[1], sys.argv[2], sys.argv[3]


def check_files(out):
    """Complete, finite lines; returns (last pose stamp s, last frame stamp s, frame rows)."""
    stamps = []
    with open(os.path.join(out, "trajectory.txt")) as f:
        text = f.read()
    assert text == "" or text.endswith("\n"), "trajectory.txt ends in a partial line"
    for n, line in enumerate(text.splitlines(), 1):
        if line.startswith("#"):
            continue
        v = [float(x) for x in line.split()]
        assert len(v) == 8 and all(math.isfinite(x) for x in v), (n, line)
        assert abs(sum(q * q for q in v[4:]) - 1.0) < 1e-6, (n, line)
        assert not stamps or v[0] > stamps[-1], (n, line)
        stamps.append(v[0])
    with open(os.path.join(out, "frames.csv")) as f:
        rows = f.read()
    assert rows.endswith("\n"), "frames.csv ends in a partial line"
    rows = rows.splitlines()[1:]
    last_frame = None
    for n, r in enumerate(rows):
        c = r.split(",")
        assert len(c) == 15 and int(c[0]) == n, r
        last_frame = int(c[1]) * 1e-9
    return (stamps[-1] if stamps else None), last_frame, len(rows)


with tempfile.TemporaryDirectory() as tmp:
    data = os.path.join(tmp, "sim")
    subprocess.run([sulvio, "-q", "simulate", "--trajectory", gt, "--calib", calib, "--out", data, "--start", "10", "--seconds", "12", "--preset", "medium"],
                   check=True, capture_output=True)
    full = os.path.join(tmp, "full")
    t0 = time.time()
    subprocess.run([sulvio, "-q", "run", data, "--out", full, "--no-progress"], check=True, capture_output=True)
    whole_s = time.time() - t0
    _, _, all_frames = check_files(full)
    print(f"whole run: {all_frames} frames in {whole_s:.1f} s")
    def started(out, p):
        # A loaded machine may start slowly: the random moment counts from the 10th frame on.
        f = os.path.join(out, "frames.csv")
        while p.poll() is None:
            if os.path.exists(f) and open(f).read().count("\n") > 10:
                return
            time.sleep(0.02)

    rng = random.Random(16)
    for k in range(3):
        out = os.path.join(tmp, f"kill{k}")
        p = subprocess.Popen([sulvio, "-q", "run", data, "--out", out, "--no-progress"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        started(out, p)
        time.sleep(rng.uniform(0.1, 0.6) * whole_s)
        p.send_signal(signal.SIGKILL)
        p.wait()
        last_pose, last_frame, n = check_files(out)
        print(f"SIGKILL {k}: {n} of {all_frames} frames recorded, last pose {last_pose}, last frame {last_frame}")
        assert 0 < n < all_frames, "the kill did not interrupt the run"
        assert not os.path.exists(os.path.join(out, "summary.json")) or json.load(open(os.path.join(out, "summary.json")))
        assert last_pose is not None and last_frame - last_pose <= 1.0, (last_pose, last_frame)
    out = os.path.join(tmp, "int")
    p = subprocess.Popen([sulvio, "-q", "run", data, "--out", out, "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    started(out, p)
    time.sleep(0.4 * whole_s)
    p.send_signal(signal.SIGINT)
    so, se = p.communicate()
    assert p.returncode == 130, (p.returncode, se[-1500:])
    s = json.load(open(os.path.join(out, "summary.json")))
    last_pose, last_frame, n = check_files(out)
    print(f"SIGINT: exit {p.returncode}, {n} frames, summary frames {s['frames']}, interrupted {s['interrupted']}")
    assert s["interrupted"] is True and s["frames"] == n and 0 < n < all_frames, (s["interrupted"], s["frames"], n)
    assert "interrupted after" in se, se[-800:]
    # A dataset path that is not UTF-8 (a file name in another encoding): the summary is still written.
    odd = os.path.join(os.fsencode(tmp), b"data\xff")
    os.symlink(os.fsencode(data), odd)
    out = os.path.join(tmp, "odd")
    subprocess.run([sulvio, "-q", "run", odd, "--out", out, "--no-progress", "--frames", "30"], check=True, capture_output=True)
    s = json.load(open(os.path.join(out, "summary.json")))
    assert s["dataset"].endswith("data\ufffd") and s["frames"] == 30, s["dataset"]
    print("killed and interrupted runs keep complete files; a non-UTF-8 path keeps its summary: ok")
