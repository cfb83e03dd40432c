#!/usr/bin/env python3
"""Plots of `sulvio report` (it calls this script with its results.json): per preset,
- bars_PRESET_f2f.png: frame-to-frame RPE per sequence, one bar per learner (mean over seeds, the
  whiskers span the seeds' lowest to highest);
- topview_PRESET_SEQUENCE.png: the ground truth and every learner's estimate from above, the estimate
  aligned by the SE(3) transform the run's own evaluation found (summary.json), lowest seed;
- error_PRESET_SEQUENCE.png: the position error of those aligned estimates over time;
- ellipses_PRESET_LEARNER.png: one of the run's uncertainty-ellipse images (`sulvio run
  --debug-images`, as `sulvio batch --debug-images-every N` asks), when it has any.
"""
import argparse, json, os, shutil, sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def read_tum(path):
    rows = [l.split() for l in open(path) if l.strip() and not l.startswith("#")]
    a = np.array([[float(x) for x in r[:4]] for r in rows])
    return a[:, 0], a[:, 1:4]


def read_gt(dataset):
    path = os.path.join(dataset, "mav0", "state_groundtruth_estimate0", "data.csv")
    if not os.path.exists(path):
        path = os.path.join(dataset, "state_groundtruth_estimate0", "data.csv")
    a = np.loadtxt(path, delimiter=",", comments="#", usecols=(0, 1, 2, 3))
    return a[:, 0] * 1e-9, a[:, 1:4]


def aligned(run_dir):
    """The run's estimate, aligned onto its ground truth by the run's SE(3) alignment; None if absent."""
    summ = json.load(open(os.path.join(run_dir, "summary.json")))
    al = summ.get("eval", {}).get("alignment_se3")
    traj = os.path.join(run_dir, "trajectory.txt")
    if not al or not os.path.exists(traj):
        return None
    t, p = read_tum(traj)
    R = np.array(al["R"]).reshape(3, 3)
    return t, (R @ p.T).T + np.array(al["t"])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--results", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    res = json.load(open(a.results))
    os.makedirs(a.out, exist_ok=True)
    written = 0
    for preset, P in res["presets"].items():
        seqs, learners = P["sequences"], P["learners"]
        runs = [r for r in res["runs"] if r["preset"] == preset]
        # Bars with the seeds' spread.
        fig, axes = plt.subplots(2, 1, figsize=(max(8, 0.6 * len(seqs) * max(2, len(learners))), 7), sharex=True)
        width = 0.8 / max(1, len(learners))
        x = np.arange(len(seqs))
        for ax, key, unit in ((axes[0], "f2f_trans_cm", "translation (cm)"), (axes[1], "f2f_rot_deg", "rotation (deg)")):
            for i, l in enumerate(learners):
                means, lo, hi = [], [], []
                for s in seqs:
                    v = [r[key] for r in runs if r["sequence"] == s and r["learner"] == l and r[key] is not None]
                    m = float(np.mean(v)) if v else np.nan
                    means.append(m)
                    lo.append(m - min(v) if v else 0)
                    hi.append(max(v) - m if v else 0)
                ax.bar(x + (i - (len(learners) - 1) / 2) * width, means, width, yerr=[lo, hi], capsize=2, label=l)
            ax.set_ylabel("f2f RPE " + unit)
            ax.grid(axis="y", alpha=0.3)
        axes[0].legend(fontsize=8, ncol=min(5, len(learners)))
        axes[1].set_xticks(x)
        axes[1].set_xticklabels(seqs, rotation=30, ha="right", fontsize=8)
        axes[0].set_title(f"frame-to-frame RPE, preset {preset}\n(mean over seeds; whiskers: lowest..highest seed)", fontsize=10)
        fig.tight_layout()
        fig.savefig(os.path.join(a.out, f"bars_{preset}_f2f.png"), dpi=110)
        plt.close(fig)
        written += 1
        # Top views and errors over time, lowest seed of each sequence.
        for s in seqs:
            rs = [r for r in runs if r["sequence"] == s]
            if not rs:
                continue
            seed = min(r["seed"] for r in rs)
            rs = [r for r in rs if r["seed"] == seed]
            try:
                tg, pg = read_gt(rs[0]["dataset"])
            except (OSError, ValueError) as e:
                print(f"plots: no ground truth for {s} ({e}); top view skipped", file=sys.stderr)
                continue
            f1, ax1 = plt.subplots(figsize=(6, 6))
            f2, ax2 = plt.subplots(figsize=(8, 3.5))
            ax1.plot(pg[:, 0], pg[:, 1], "k-", lw=2, alpha=0.4, label="ground truth")
            for r in sorted(rs, key=lambda r: learners.index(r["learner"]) if r["learner"] in learners else 99):
                al = aligned(r["dir"])
                if al is None:
                    continue
                t, p = al
                ax1.plot(p[:, 0], p[:, 1], lw=1, label=r["learner"])
                inside = (t >= tg[0]) & (t <= tg[-1])
                g = np.column_stack([np.interp(t[inside], tg, pg[:, k]) for k in range(3)])
                ax2.plot(t[inside] - tg[0], 100 * np.linalg.norm(p[inside] - g, axis=1), lw=1, label=r["learner"])
            ax1.set_aspect("equal", adjustable="datalim")
            ax1.set_xlabel("x (m)")
            ax1.set_ylabel("y (m)")
            ax1.set_title(f"{s}, preset {preset}, seed {seed}\ntop view, estimates SE(3)-aligned", fontsize=10)
            ax1.legend(fontsize=8)
            ax1.grid(alpha=0.3)
            ax2.set_xlabel("time (s)")
            ax2.set_ylabel("position error (cm)")
            ax2.set_title(f"{s}, preset {preset}, seed {seed}: position error of the aligned estimates", fontsize=10)
            ax2.legend(fontsize=8)
            ax2.grid(alpha=0.3)
            for f, name in ((f1, "topview"), (f2, "error")):
                f.tight_layout()
                f.savefig(os.path.join(a.out, f"{name}_{preset}_{s}.png"), dpi=110)
                plt.close(f)
                written += 1
        # One uncertainty-ellipse image per learner, when its runs drew some.
        for l in learners:
            for r in sorted((r for r in runs if r["learner"] == l), key=lambda r: (r["sequence"], r["seed"])):
                d = os.path.join(r["dir"], "debug")
                imgs = sorted(f for f in os.listdir(d) if f.endswith(".png")) if os.path.isdir(d) else []
                if imgs:
                    tag = l.replace(":", "_").replace("=", "").replace(",", "_")
                    shutil.copyfile(os.path.join(d, imgs[len(imgs) // 2]), os.path.join(a.out, f"ellipses_{preset}_{tag}.png"))
                    written += 1
                    break
    print(f"plots: {written} images in {a.out}")


if __name__ == "__main__":
    main()
