#!/usr/bin/env python3
"""The learners' benchmark (scripts/bench-learners calls it): every (sequence, seed, learner) is one
`sulvio run --deterministic --truth-calibration` on a simulated whole sequence, J at a time; missing
sequences are simulated first (sulvio simulate, preset and seed as asked). Then the report:

- the paper's Table 1 layout: frame-to-frame RPE, translation (cm) and rotation (deg), per sequence
  and learner, mean over seeds, the best non-oracle value in bold; the ATE (se3) table;
- each learner's change against the baseline (the first learner) in %, per sequence, the mean over
  sequences, and its spread over seeds (min..max of the per-seed means);
- calibration against the simulator's truth: per observation (median NEES, ideal 1.386; share inside
  the 95% bound, ideal 95%), per landmark (median NEES, ideal 2.366; share inside 95%), and the
  window's relative-pose NEES (mean, ideal 6);
- the learner's time as a share of all processing, from the same runs (the truth comparison runs
  inside the timed calls, so these shares are upper bounds; --no-calibration for clean timing).

A learner is NAME or NAME:KEY=VALUE,KEY=VALUE (options, e.g. uniform:sigma_px=0.3).
"""
import argparse, concurrent.futures, json, os, subprocess, sys, time

SEQS = ["MH_01_easy", "MH_02_easy", "MH_03_medium", "MH_04_difficult", "V1_01_easy", "V1_02_medium", "V1_03_difficult", "V2_01_easy", "V2_03_difficult"]


def tag(spec):
    return spec.replace(":", "_").replace("=", "").replace(",", "_")


def parse_spec(spec):
    name, _, opts = spec.partition(":")
    return name, [o for o in opts.split(",") if o]


def folder_of(a, seq, seed):
    return os.path.join(a.sim_dir, f"{seq}_{a.preset}_seed{seed}")


def simulate(a, seq, seed):
    folder = folder_of(a, seq, seed)
    if os.path.isdir(os.path.join(folder, "mav0")):
        return
    gt = os.path.join(a.gt_dir, "V1_01_easy_original.txt" if seq == "V1_01_easy" else f"{seq}.txt")
    print(f"== simulating {seq} (preset {a.preset}, seed {seed})", flush=True)
    subprocess.run([a.sulvio, "-q", "simulate", "--trajectory", gt, "--calib", a.calib, "--out", folder, "--preset", a.preset, "--seed", str(seed)],
                   check=True)


def run_one(a, seq, seed, spec):
    name, opts = parse_spec(spec)
    out = os.path.join(a.out, f"{seq}_{a.preset}_seed{seed}_{tag(spec)}")
    summary = os.path.join(out, "summary.json")
    if os.path.exists(summary) and not a.rerun:
        return out, "kept"
    cmd = [a.sulvio, "-q", "run", folder_of(a, seq, seed), "--learner", name, "--out", out, "--no-progress"]
    if not a.threads:
        cmd.append("--deterministic")
    if a.calibration:
        cmd.append("--truth-calibration")
    for o in opts:
        cmd += ["--learner-option", o]
    t0 = time.time()
    with open(out + ".log", "w") as log:
        r = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT)
    return out, f"exit {r.returncode} in {time.time() - t0:.0f} s"


def load(a, seq, seed, spec):
    p = os.path.join(a.out, f"{seq}_{a.preset}_seed{seed}_{tag(spec)}", "summary.json")
    return json.load(open(p)) if os.path.exists(p) else None


def mean(v):
    v = [x for x in v if x is not None]
    return sum(v) / len(v) if v else None


def fmt(x, d=3):
    return "–" if x is None else f"{x:.{d}f}"


def report(a):
    L = a.learners
    base = L[0]
    res = {(s, seed, l): load(a, s, seed, l) for s in a.sequences for seed in a.seeds for l in L}

    def metric(j, key):
        if not j or "eval" not in j or key not in j["eval"]:
            return None
        return j["eval"][key]

    lines = []
    w = lines.append
    w(f"# Learners on simulated EuRoC: preset {a.preset}, seeds {','.join(map(str, a.seeds))}\n")
    w(f"Each cell: mean over seeds. Runs: `sulvio run --deterministic{' --truth-calibration' if a.calibration else ''}` on whole sequences.\n")
    # Table 1 layout.
    w("## Frame-to-frame RPE (the paper's Table 1 layout): translation cm / rotation deg\n")
    w("| sequence | " + " | ".join(L) + " |")
    w("|---|" + "---|" * len(L))
    cell = {}
    best_count = {l: [0, 0] for l in L}
    for s in a.sequences:
        row = []
        vals = {}
        for l in L:
            t = mean([metric(res[(s, seed, l)], "f2f_trans_rmse_cm") for seed in a.seeds])
            r = mean([metric(res[(s, seed, l)], "f2f_rot_rmse_deg") for seed in a.seeds])
            vals[l] = (t, r)
            cell[(s, l)] = (t, r)
        cand = [l for l in L if not l.startswith("oracle")]
        bt = min((vals[l][0] for l in cand if vals[l][0] is not None), default=None)
        br = min((vals[l][1] for l in cand if vals[l][1] is not None), default=None)
        for l in cand:
            best_count[l][0] += vals[l][0] is not None and vals[l][0] == bt
            best_count[l][1] += vals[l][1] is not None and vals[l][1] == br
        for l in L:
            t, r = vals[l]
            ts, rs = fmt(t, 4), fmt(r, 4)
            n = sum(1 for seed in a.seeds if res[(s, seed, l)])
            if 0 < n < len(a.seeds):
                rs += f" ({n} of {len(a.seeds)} seeds)"
            if t is not None and t == bt and not l.startswith("oracle"):
                ts = f"**{ts}**"
            if r is not None and r == br and not l.startswith("oracle"):
                rs = f"**{rs}**"
            row.append(f"{ts} / {rs}")
        w(f"| {s} | " + " | ".join(row) + " |")
    w("\nBold: the best value among the learners that do not know the truth (the oracle is the ceiling). Best in "
      + ", ".join(f"`{l}` {best_count[l][0]}/{best_count[l][1]}" for l in L if not l.startswith("oracle")) + " sequences (translation/rotation).\n")

    w("## ATE (se3 alignment), mm\n")
    w("| sequence | " + " | ".join(L) + " |")
    w("|---|" + "---|" * len(L))
    for s in a.sequences:
        w(f"| {s} | " + " | ".join(fmt(None if mean([metric(res[(s, seed, l)], 'ate_se3_rmse_m') for seed in a.seeds]) is None else
                                       1000 * mean([metric(res[(s, seed, l)], 'ate_se3_rmse_m') for seed in a.seeds]), 2) for l in L) + " |")

    def change(l, s, seed, key):
        x, b = metric(res[(s, seed, l)], key), metric(res[(s, seed, base)], key)
        return 100.0 * (x / b - 1.0) if x is not None and b else None

    keys = [("f2f_trans_rmse_cm", "f2f trans"), ("f2f_rot_rmse_deg", "f2f rot"), ("ate_se3_rmse_m", "ATE se3")]
    w(f"\n## Change against `{base}` per sequence (%, negative is better; mean over the seeds where both ran)\n")
    w("| sequence | " + " | ".join(f"{l} trans / rot" for l in L[1:]) + " |")
    w("|---|" + "---|" * (len(L) - 1))
    for s in a.sequences:
        row = []
        for l in L[1:]:
            t = mean([change(l, s, seed, "f2f_trans_rmse_cm") for seed in a.seeds])
            r = mean([change(l, s, seed, "f2f_rot_rmse_deg") for seed in a.seeds])
            row.append(f"{fmt(t, 1)} / {fmt(r, 1)}")
        w(f"| {s} | " + " | ".join(row) + " |")

    w(f"\n## Change against `{base}` (%): mean over sequences (each the mean over its seeds); [min..max] of the per-seed means, each over the sequences that seed ran; complete pairs only\n")
    w("| learner | f2f trans | f2f rot | ATE se3 | sequences better (trans / rot) |")
    w("|---|---|---|---|---|")
    summary = {}
    for l in L[1:]:
        out = []
        for key, _ in keys:
            per_seq = [mean([change(l, s, seed, key) for seed in a.seeds]) for s in a.sequences]
            per_seed = [mean([change(l, s, seed, key) for s in a.sequences]) for seed in a.seeds]
            per_seed = [x for x in per_seed if x is not None]
            m = mean(per_seq)
            spread = f"[{fmt(min(per_seed), 1)}..{fmt(max(per_seed), 1)}]" if per_seed else ""
            out.append(f"{fmt(m, 1)} {spread}")
            summary.setdefault(l, {})[key] = {"mean_change_pct": m, "per_seed_mean_pct": per_seed, "per_sequence_pct": per_seq}
        counts = []
        for key in ["f2f_trans_rmse_cm", "f2f_rot_rmse_deg"]:
            ch = [mean([change(l, s, seed, key) for seed in a.seeds]) for s in a.sequences]
            ch = [x for x in ch if x is not None]
            counts.append(f"{sum(1 for x in ch if x < 0)}/{len(ch)}")
        w(f"| {l} | " + " | ".join(out) + f" | {' / '.join(counts)} |")

    if a.calibration:
        w("\n## Calibration against the simulator's truth (means over all runs)\n")
        w("| learner | obs median NEES (1.386) | obs inside 95% | tracking inside 95% | landmark median NEES (2.366) | landmark inside 95% | window NEES (6) |")
        w("|---|---|---|---|---|---|---|")
        for l in L:
            js = [res[(s, seed, l)] for s in a.sequences for seed in a.seeds if res[(s, seed, l)] and "calibration" in res[(s, seed, l)]]
            c = lambda k, f: mean([j["calibration"][k][f] for j in js])
            wn = mean([j.get("window_nees", {}).get("mean") for j in js])
            w(f"| {l} | {fmt(c('window_observations', 'median_nees'), 2)} | {fmt(c('window_observations', 'within_95'), 3)} | "
              f"{fmt(c('tracking_observations', 'within_95'), 3)} | {fmt(c('landmarks', 'median_nees'), 2)} | {fmt(c('landmarks', 'within_95'), 3)} | {fmt(wn, 2)} |")

    w("\n## Time\n")
    w("| learner | learner share of processing | frames/s | tracking p50 ms | BA ms per keyframe |")
    w("|---|---|---|---|---|")
    for l in L:
        js = [res[(s, seed, l)] for s in a.sequences for seed in a.seeds if res[(s, seed, l)]]
        share = mean([j["timing_ms"]["share"].get("learner") for j in js])
        w(f"| {l} | {fmt(None if share is None else 100 * share, 2)}% | {fmt(mean([j['frames_per_s'] for j in js]), 1)} | "
          f"{fmt(mean([j['timing_ms']['tracking']['median'] for j in js]), 2)} | {fmt(mean([j['timing_ms']['ba_per_keyframe']['mean'] for j in js]), 2)} |")
    missing = [k for k, v in res.items() if v is None]
    if missing:
        w(f"\nMissing runs ({len(missing)}): " + ", ".join(f"{s}/seed{seed}/{l}" for s, seed, l in missing[:20]))
    text = "\n".join(lines) + "\n"
    print(text)
    if a.report:
        with open(a.report, "w") as f:
            f.write(text)
    if a.json:
        flat = [{"sequence": s, "seed": seed, "learner": l, "summary": v} for (s, seed, l), v in res.items() if v]
        with open(a.json, "w") as f:
            json.dump({"preset": a.preset, "seeds": a.seeds, "learners": L, "changes": summary, "runs": flat}, f, indent=1)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sulvio", required=True)
    p.add_argument("--gt-dir", required=True)
    p.add_argument("--calib", required=True)
    p.add_argument("--sim-dir", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--preset", default="medium")
    p.add_argument("--seeds", default="1")
    p.add_argument("--learners", default="uniform;geometric;multiview;quality;oracle", help="separated by ';' (a learner's options by ',')")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--threads", action="store_true", help="two-thread runs (default: deterministic, one thread each)")
    p.add_argument("--no-calibration", dest="calibration", action="store_false")
    p.add_argument("--rerun", action="store_true", help="run again even where a summary exists")
    p.add_argument("--report-only", action="store_true")
    p.add_argument("--report", help="write the markdown report here too")
    p.add_argument("--json", help="write every summary and the changes here")
    p.add_argument("sequences", nargs="*")
    a = p.parse_args()
    a.seeds = [int(s) for s in a.seeds.split(",")]
    a.learners = [l for l in a.learners.split(";") if l]
    a.sequences = a.sequences or SEQS
    os.makedirs(a.out, exist_ok=True)
    if not a.report_only:
        for seed in a.seeds:
            for s in a.sequences:
                simulate(a, s, seed)
        jobs = [(s, seed, l) for seed in a.seeds for s in a.sequences for l in a.learners]
        done = 0
        t0 = time.time()
        with concurrent.futures.ThreadPoolExecutor(max_workers=a.jobs) as ex:
            futs = {ex.submit(run_one, a, s, seed, l): (s, seed, l) for s, seed, l in jobs}
            for f in concurrent.futures.as_completed(futs):
                done += 1
                out, status = f.result()
                el = time.time() - t0
                print(f"[{done}/{len(jobs)}] {os.path.basename(out)}: {status} (elapsed {el / 60:.1f} min, ETA {el / done * (len(jobs) - done) / 60:.1f} min)",
                      flush=True)
    report(a)


if __name__ == "__main__":
    main()
