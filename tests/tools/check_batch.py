#!/usr/bin/env python3
"""`sulvio batch` and `sulvio report` end to end on a small sweep (one bundled trajectory simulated for
3 s with 2 seeds, 2 learners):
- the local pool: every job finishes, each sequence is rendered once, batch.json records the command
  line, the git commit and every job; a second invocation finds everything finished and runs nothing;
  the same folder with another segment is refused, not reused; an unknown learner is refused before
  anything runs; a run that fails is reported with its log while the other runs finish, and the exit
  code says so;
- --emit-jobs with relative paths: one self-contained command per run, run by GNU parallel from
  another folder into a fresh one, renders each sequence once and gives the same results
  (deterministic runs: the same trajectories, byte for byte);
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
    runs = sorted(d for d in os.listdir(os.path.join(a, "runs")) if not d.endswith((".log", ".job")))
    assert runs == ["V1_01_easy_medium_seed1__geometric", "V1_01_easy_medium_seed1__uniform", "V1_01_easy_medium_seed2__geometric",
                    "V1_01_easy_medium_seed2__uniform"], runs
    sims = sorted(os.listdir(os.path.join(a, "sim")))
    assert [s for s in sims if not s.endswith((".log", ".job"))] == ["V1_01_easy_medium_seed1", "V1_01_easy_medium_seed2"], sims
    rec = json.load(open(os.path.join(a, "batch.json")))
    inv = rec["invocations"][0]
    assert inv["git_commit"] and "batch" in inv["command_line"] and len(inv["jobs"]) == 6, inv
    assert all(j["status"] == "done" for j in inv["jobs"]) and inv["stopped"] is False and inv["wall_s"] > 0, inv["jobs"]
    for d in runs:
        s = json.load(open(os.path.join(a, "runs", d, "summary.json")))
        assert s["simulation"]["preset"] == "medium" and not s["interrupted"] and s["eval"]["ate_se3_rmse_m"] < 0.02, s

    # Resumed: nothing left to do.
    r = sh([sulvio, "batch", *common, "--learners", "uniform,geometric", "--jobs", "2", "--out", a])
    assert "0 of 0 jobs done" in r.stdout, r.stdout
    again = json.load(open(os.path.join(a, "batch.json")))["invocations"]
    assert len(again) == 2 and all(j["status"] == "finished before" for j in again[1]["jobs"]), again[1]["jobs"]

    # Another segment into the same folder: refused, nothing reused.
    other = [x if x != "3" else "2.5" for x in common]
    r = sh([sulvio, "batch", *other, "--learners", "uniform", "--out", a], ok=False)
    assert r.returncode == 1 and "was made by another command" in r.stderr, (r.returncode, r.stderr[-800:])
    # An unknown learner: refused before anything runs, naming the known ones.
    r = sh([sulvio, "batch", *common, "--learners", "uniform,nosuchlearner", "--out", a], ok=False)
    assert r.returncode == 1 and "unknown learner 'nosuchlearner'" in r.stderr and "multiview" in r.stderr, r.stderr[-800:]
    # A run that fails (a bad option value, found by the run itself): reported with its log, the
    # other new runs finish, exit code 1.
    r = sh([sulvio, "batch", *common, "--learners", "uniform:sigma_px=0.5,multiview:lambda=abc", "--jobs", "2", "--out", a], ok=False)
    assert r.returncode == 1, r.returncode
    assert "FAILED V1_01_easy_medium_seed1__multiview_lambda_abc" in r.stderr and "lambda" in r.stderr.split("FAILED", 1)[1], r.stderr[-2000:]
    assert "2 of 4 jobs done" in r.stdout and "2 failed" in r.stdout, r.stdout
    for seed in (1, 2):
        assert json.load(open(os.path.join(a, "runs", f"V1_01_easy_medium_seed{seed}__uniform_sigma_px_0.5", "summary.json")))["learner_label"] == "uniform:sigma_px=0.5"

    # The same sweep as job lines through GNU parallel, into another folder: the lines are written with
    # relative paths from one folder and run from another.
    b = os.path.join(tmp, "b")
    jobs = os.path.join(tmp, "jobs.txt")
    rel = [os.path.relpath(x, tmp) if x in (gt, calib) else x for x in common]
    rel = [f"V1_01_easy={os.path.relpath(gt, tmp)}" if x.startswith("V1_01_easy=") else x for x in rel]
    sh([sulvio, "batch", *rel, "--learners", "uniform,geometric", "--out", "b", "--emit-jobs", jobs], cwd=tmp)
    lines = open(jobs).read().splitlines()
    assert len(lines) == 4, lines
    elsewhere = os.path.join(tmp, "elsewhere")
    os.makedirs(elsewhere)
    sh(["parallel", "--will-cite", "--halt", "never", "--jobs", "2"], input="\n".join(lines) + "\n", cwd=elsewhere)
    assert os.listdir(elsewhere) == [], os.listdir(elsewhere)
    for seed in (1, 2):
        log = open(os.path.join(b, "sim", f"V1_01_easy_medium_seed{seed}.log")).read()
        assert log.count("wrote ") == 1 and log.count("exists: kept") == 1, log[-1500:]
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
    assert len(rows) == 6, rows  # the 4 runs of both folders once, and folder a's uniform:sigma_px=0.5
    assert {(x["learner"], x["seed"]) for x in rows} == {(l, s) for l in ("uniform", "geometric", "uniform:sigma_px=0.5") for s in ("1", "2")}, rows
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
