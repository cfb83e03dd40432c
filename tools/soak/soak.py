#!/usr/bin/env python3
"""Soak: a long simulated sequence through `sulvio run`, its memory sampled as it goes.

The sequence is V1_01's real trajectory played forward, backward, forward, ... (each leg starts where
the last one ended, at rest as EuRoC's sequences are) until it is MINUTES long, rendered once by
`sulvio simulate`. The run's resident set size (VmRSS) is read from /proc every 0.5 s; the table gives
it at every tenth of the run, and the slope of a line through the second half (MB per 1000 frames),
which is zero for memory that does not grow.

    soak.py SULVIO --gt GT --calib CALIB --out DIR [--minutes M] [--markdown FILE]
"""
import argparse
import json
import os
import subprocess
import sys
import time


def ping_pong(gt, out, seconds):
    rows = [l.split() for l in open(gt) if l.strip() and not l.startswith("#")]
    t = [float(r[0]) for r in rows]
    span = t[-1] - t[0]
    with open(out, "w") as f:
        f.write("# timestamp(s) tx ty tz qx qy qz qw  (V1_01 forward and backward, legs of %.1f s)\n" % span)
        offset, leg = 0.0, 0
        while offset < seconds + 5.0:
            order = range(len(rows)) if leg % 2 == 0 else range(len(rows) - 1, -1, -1)
            first = True
            for i in order:
                if leg > 0 and first:  # the join sample is the last leg's end
                    first = False
                    continue
                tau = (t[i] - t[0]) if leg % 2 == 0 else (t[-1] - t[i])
                f.write("%.9f %s\n" % (t[0] + offset + tau, " ".join(rows[i][1:])))
            offset += span
            leg += 1


def rss_mb(pid):
    try:
        for line in open("/proc/%d/status" % pid):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sulvio")
    ap.add_argument("--gt", required=True)
    ap.add_argument("--calib", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--markdown")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    seconds = 60.0 * a.minutes
    gt = os.path.join(a.out, "gt_pingpong.txt")
    ping_pong(a.gt, gt, seconds)
    seq = os.path.join(a.out, "seq_%gmin" % a.minutes)  # reused (--if-missing) only at this length
    t0 = time.time()
    subprocess.run([a.sulvio, "-q", "simulate", "--trajectory", gt, "--calib", a.calib, "--out", seq, "--seconds", str(seconds),
                    "--preset", "medium", "--seed", "1", "--if-missing"], check=True, stdout=subprocess.DEVNULL)
    print("sequence: %.0f s simulated (rendered in %.0f s, or found)" % (seconds, time.time() - t0), flush=True)
    run = os.path.join(a.out, "run")
    log = open(os.path.join(a.out, "run.log"), "w")
    p = subprocess.Popen([a.sulvio, "run", seq, "--no-progress", "--out", run], stdout=log, stderr=subprocess.STDOUT)
    samples = []  # (wall s, frames written, RSS MB)
    start = time.time()
    frames_csv = os.path.join(run, "frames.csv")
    while p.poll() is None:
        r = rss_mb(p.pid)
        try:
            with open(frames_csv, "rb") as f:
                frames = max(0, f.read().count(b"\n") - 1)
        except OSError:
            frames = 0
        if r is not None:
            samples.append((time.time() - start, frames, r))
        time.sleep(0.5)
    rc = p.returncode
    if not samples:
        print("the run ended (exit code %s) before its memory could be sampled; see %s" % (rc, log.name))
        return 1
    summary = json.load(open(os.path.join(run, "summary.json"))) if os.path.exists(os.path.join(run, "summary.json")) else {}
    lines = ["| wall [s] | frames | RSS [MB] |", "|---|---|---|"]
    for k in range(11):
        s = samples[min(len(samples) - 1, k * (len(samples) - 1) // 10)]
        lines.append("| %.0f | %d | %.1f |" % s)
    half = [s for s in samples if s[1] >= samples[-1][1] / 2] or samples
    n = len(half)
    mx = sum(s[1] for s in half) / n
    my = sum(s[2] for s in half) / n
    sxx = sum((s[1] - mx) ** 2 for s in half)
    slope = sum((s[1] - mx) * (s[2] - my) for s in half) / sxx * 1000.0 if sxx > 0 else float("nan")
    peak = max(s[2] for s in samples)
    ate = summary.get("eval", {}).get("ate_se3_rmse_m")
    text = "\n".join(lines) + "\n\n" + (
        "exit code %s; %s frames in %.0f s (%.1f frames/s), %s restarts, ATE %s; RSS peak %.1f MB, over the second half "
        "%.3f MB per 1000 frames (%d samples)\n" % (
            rc, summary.get("frames"), samples[-1][0], summary.get("frames_per_s", float("nan")), summary.get("restarts"),
            "%.3f m" % ate if ate is not None else "-", peak, slope, n))
    print(text)
    if a.markdown:
        open(a.markdown, "w").write(text)
    return 0 if rc == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
