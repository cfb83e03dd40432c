#!/usr/bin/env python3
"""`sulvio batch` and `sulvio report` end to end on a small sweep (one bundled trajectory simulated for
3 s with 2 seeds, 2 learners):
- the local pool: every job finishes, each sequence is rendered once, batch.json records the command
  line, the git commit and every job; a second invocation finds everything finished and runs nothing;
  a failing learner is reported with its log while the other runs finish, and the exit code says so;
- --emit-jobs: one self-contained command per run, run by GNU parallel into a fresh folder, gives
  the same results (deterministic runs: the same trajectories, byte for byte);
- the report merges both folders (the same runs once), writes report.md with the paper's Table 1,
  results.csv with one row per run and results.json, and its plots."""
import csv, hashlib, json, os, subprocess, sys, tempfile

sulvio, gt, calib = sys.argv[1], sys.argv[2], sys.argv[3]


def sh(cmd, ok=True, **kw):
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if ok:
        assert r.returncode == 0, (cmd, r.stdout[-2000:], r.stderr[-3000:])
    return r


def md5(p):
    return hashlib.md5(open(p, "rb").read()).hexdigest()


with tempfile.TemporaryDirectory() as tmp:
    common = ["--simulate-from", f"V1_01_easy={gt}", "--calib", calib, "--start", "10", "--seconds", "3", "--seeds", "2", "--deterministic"]
    a = os.path.join(tmp, "a")
    r = sh([sulvio, "batch", *common, "--learners", "uniform,geometric", "--jobs", "2", "--out", a])
    print(r.stdout.strip())
    assert "6 of 6 jobs done" in r.stdout, r.stdout  # 2 simulations + 4 runs
    runs = sorted(d for d in os.listdir(os.path.join(a, "runs")) if not d.endswith(".log"))
    assert runs == ["V1_01_easy_medium_seed1__geometric", "V1_01_easy_medium_seed1__uniform", "V1_01_easy_medium_seed2__geometric",
                    "V1_01_easy_medium_seed2__uniform"], runs
    sims = sorted(os.listdir(os.path.join(a, "sim")))
    assert [s for s in sims if not s.endswith(".log")] == ["V1_01_easy_medium_seed1", "V1_01_easy_medium_seed2"], sims
    rec = json.load(open(os.path.join(a, "batch.json")))
    inv = rec["invocations"][0]
    assert inv["git_commit"] and "batch" in inv["command_line"] and len(inv["jobs"]) == 6, inv
    for d in runs:
        s = json.load(open(os.path.join(a, "runs", d, "summary.json")))
        assert s["simulation"]["preset"] == "medium" and not s["interrupted"] and s["eval"]["ate_se3_rmse_m"] < 0.02, s

    # Resumed: nothing left to do.
    r = sh([sulvio, "batch", *common, "--learners", "uniform,geometric", "--jobs", "2", "--out", a])
    assert "0 of 0 jobs done" in r.stdout, r.stdout
    assert len(json.load(open(os.path.join(a, "batch.json")))["invocations"]) == 2

    # One failing learner: reported with its log, the other runs go on, exit code 1.
    r = sh([sulvio, "batch", *common, "--learners", "uniform,nosuchlearner", "--jobs", "2", "--out", a], ok=False)
    assert r.returncode == 1, r.returncode
    assert "FAILED V1_01_easy_medium_seed1__nosuchlearner" in r.stderr and "nosuchlearner" in r.stderr.split("FAILED", 1)[1], r.stderr[-2000:]
    assert "0 of 2 jobs done" in r.stdout and "2 failed" in r.stdout, r.stdout

    # The same sweep as job lines through GNU parallel, into another folder.
    b = os.path.join(tmp, "b")
    jobs = os.path.join(tmp, "jobs.txt")
    sh([sulvio, "batch", *common, "--learners", "uniform,geometric", "--out", b, "--emit-jobs", jobs])
    lines = open(jobs).read().splitlines()
    assert len(lines) == 4, lines
    sh(["parallel", "--will-cite", "--halt", "never", "--jobs", "2"], input="\n".join(lines) + "\n")
    for d in runs:
        ta, tb = os.path.join(a, "runs", d, "trajectory.txt"), os.path.join(b, "runs", d, "trajectory.txt")
        assert md5(ta) == md5(tb), (d, "the job lines give another trajectory than the pool")
    # Running the lines again does nothing (each skips its finished run).
    t0 = os.path.getmtime(os.path.join(b, "runs", runs[0], "summary.json"))
    sh(["bash", "-c", lines[0]])
    assert os.path.getmtime(os.path.join(b, "runs", runs[0], "summary.json")) == t0

    # The report over both folders: the same runs count once.
    rep = os.path.join(tmp, "report")
    r = sh([sulvio, "report", os.path.join(a, "runs"), os.path.join(b, "runs"), "--out", rep])
    print(r.stdout.strip())
    rows = list(csv.DictReader(open(os.path.join(rep, "results.csv"))))
    assert len(rows) == 4, rows
    assert {(x["learner"], x["seed"]) for x in rows} == {("uniform", "1"), ("uniform", "2"), ("geometric", "1"), ("geometric", "2")}, rows
    md = open(os.path.join(rep, "report.md")).read()
    assert "the paper's Table 1" in md and "| V1_01_easy |" in md and "Change against `uniform`" in md, md[:2000]
    res = json.load(open(os.path.join(rep, "results.json")))
    cell = res["presets"]["medium"]["mean_over_seeds"]["V1_01_easy"]["geometric"]
    want = sum(float(x["f2f_trans_cm"]) for x in rows if x["learner"] == "geometric") / 2
    assert abs(cell["f2f_trans_cm"] - want) < 1e-9 * want and cell["seeds"] == [1, 2], (cell, want)
    plots = sorted(os.listdir(os.path.join(rep, "plots")))
    for p in ["bars_medium_f2f.png", "topview_medium_V1_01_easy.png", "error_medium_V1_01_easy.png"]:
        assert p in plots and os.path.getsize(os.path.join(rep, "plots", p)) > 10000, (p, plots)
    print("batch, job lines through GNU parallel and report: ok")
