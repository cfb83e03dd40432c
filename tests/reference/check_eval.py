#!/usr/bin/env python3
"""Independent reference for `sulvio eval`.

Re-implements, in numpy and from the published definitions, what evo computes (evo_ape with --align /
--align --correct_scale: timestamp association of evo.core.sync, Umeyama 1991 alignment, APE
translation statistics) plus the paper's frame-to-frame RPE, the rpg_trajectory_evaluation posyaw
alignment and distance-based RPE. Runs `sulvio eval --json`, then compares every figure.

evo itself cannot be installed here (no PyPI), so this script is the cross-check; it shares no code
with the C++ implementation (float seconds and scipy-free rotation algebra, as evo does).

Exit code 0 when all figures agree to 1e-6 relative (1e-9 absolute), 1 otherwise.
"""
import argparse
import json
import math
import subprocess
import sys
import tempfile

import numpy as np


def read_traj(path):
    """Return (stamps_s, positions Nx3, quats Nx4 as w,x,y,z)."""
    stamps, pos, quat = [], [], []
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line or line[0] in "#%":
                continue
            if "," in line:  # EuRoC csv: t_ns, p, q_wxyz
                v = [float(x) for x in line.split(",")[:8]]
                stamps.append(v[0] * 1e-9)
                pos.append(v[1:4])
                quat.append(v[4:8])
            else:  # TUM: t, p, q_xyzw
                v = [float(x) for x in line.split()]
                stamps.append(v[0])
                pos.append(v[1:4])
                quat.append([v[7], v[4], v[5], v[6]])
    q = np.array(quat)
    q /= np.linalg.norm(q, axis=1)[:, None]
    return np.array(stamps), np.array(pos), q


def quat_to_R(q):
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def angle(R):
    """Rotation angle of R in radians, robust near 0 and pi (via the quaternion norm ratio)."""
    c = (np.trace(R) - 1.0) / 2.0
    s = np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    return math.atan2(s, c)


def associate(t_gt, t_est, max_diff):
    """evo.core.sync.associate_trajectories: iterate the shorter list, argmin in the longer."""
    est_longer = len(t_est) > len(t_gt)
    short, long_ = (t_gt, t_est) if est_longer else (t_est, t_gt)
    pairs = []
    for i, t in enumerate(short):
        d = np.abs(long_ - t)
        j = int(np.argmin(d))
        if d[j] <= max_diff:
            pairs.append((i, j) if est_longer else (j, i))
    return pairs


def umeyama(x, y, with_scale):
    """Umeyama 1991: y ~ c R x + t. x, y are 3xN."""
    n = x.shape[1]
    mx, my = x.mean(axis=1), y.mean(axis=1)
    sigma_x = 1.0 / n * (np.linalg.norm(x - mx[:, None]) ** 2)
    cov = 1.0 / n * (y - my[:, None]) @ (x - mx[:, None]).T
    u, d, vt = np.linalg.svd(cov)
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0.0:
        s[2, 2] = -1
    r = u @ s @ vt
    c = 1.0 / sigma_x * np.trace(np.diag(d) @ s) if with_scale else 1.0
    t = my - c * r @ mx
    return r, t, c


def posyaw(p_est, p_gt):
    """rpg_trajectory_evaluation's yaw-only alignment: theta = pi/2 - atan2(B, A)."""
    mu_e, mu_g = p_est.mean(axis=0), p_gt.mean(axis=0)
    C = (p_est - mu_e).T @ (p_gt - mu_g)
    A = C[0, 1] - C[1, 0]
    B = C[0, 0] + C[1, 1]
    th = math.pi / 2 - math.atan2(B, A)
    R = np.array([[math.cos(th), -math.sin(th), 0], [math.sin(th), math.cos(th), 0], [0, 0, 1]])
    return R, mu_g - R @ mu_e, 1.0


def stats(e):
    e = np.asarray(e)
    return {"rmse": math.sqrt(np.mean(e ** 2)), "mean": float(np.mean(e)), "median": float(np.median(e)),
            "std": float(np.std(e)), "min": float(np.min(e)), "max": float(np.max(e)), "count": len(e)}


def reference(gt_path, est_path, align, max_diff, distances):
    tg, pg, qg = read_traj(gt_path)
    te, pe, qe = read_traj(est_path)
    pairs = associate(tg, te, max_diff)
    ig = [a for a, _ in pairs]
    ie = [b for _, b in pairs]
    pg, qg, pe, qe = pg[ig], qg[ig], pe[ie], qe[ie]
    if align == "none":
        R, t, c = np.eye(3), np.zeros(3), 1.0
    elif align == "posyaw":
        R, t, c = posyaw(pe, pg)
    else:
        R, t, c = umeyama(pe.T, pg.T, align == "sim3")
    # Aligned estimate poses as 4x4.
    G, E = [], []
    for k in range(len(pairs)):
        Tg = np.eye(4)
        Tg[:3, :3], Tg[:3, 3] = quat_to_R(qg[k]), pg[k]
        Te = np.eye(4)
        Te[:3, :3], Te[:3, 3] = R @ quat_to_R(qe[k]), c * R @ pe[k] + t
        G.append(Tg)
        E.append(Te)
    ate = [np.linalg.norm(G[k][:3, 3] - E[k][:3, 3]) for k in range(len(G))]
    f2f_t, f2f_r = [], []
    for k in range(len(G) - 1):
        rg = np.linalg.inv(G[k]) @ G[k + 1]
        re = np.linalg.inv(E[k]) @ E[k + 1]
        f2f_t.append(np.linalg.norm(re[:3, 3] - rg[:3, 3]))
        # Paper: arccos((trace(R_est^T R_gt) - 1) / 2); evaluated stably.
        f2f_r.append(math.degrees(angle(re[:3, :3].T @ rg[:3, :3])))
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pg, axis=0), axis=1))])
    rpe = []
    for d in distances:
        et, er = [], []
        for i in range(len(G)):
            later = np.nonzero(s[i + 1:] - s[i] >= d)[0]
            if len(later) == 0:
                break
            j = i + 1 + later[0]
            err = np.linalg.inv(np.linalg.inv(G[i]) @ G[j]) @ (np.linalg.inv(E[i]) @ E[j])
            et.append(np.linalg.norm(err[:3, 3]))
            er.append(math.degrees(angle(err[:3, :3])))
        if et:
            rpe.append({"distance_m": d, "trans_m": stats(et), "rot_deg": stats(er)})
    a = stats(ate)
    return {"pairs": len(pairs), "ate_rmse_m": a["rmse"], "ate_mean_m": a["mean"], "ate_median_m": a["median"],
            "ate_std_m": a["std"], "ate_min_m": a["min"], "ate_max_m": a["max"],
            "f2f_trans_rmse_cm": 100.0 * stats(f2f_t)["rmse"], "f2f_rot_rmse_deg": stats(f2f_r)["rmse"],
            "scale": c, "rpe": rpe}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sulvio", required=True)
    ap.add_argument("--gt", required=True)
    ap.add_argument("--est", required=True)
    ap.add_argument("--align", default="se3")
    ap.add_argument("--max-diff", type=float, default=0.01)
    args = ap.parse_args()
    distances = [1.0, 2.0, 5.0, 10.0]

    with tempfile.NamedTemporaryFile(suffix=".json") as tmp:
        subprocess.run([args.sulvio, "-q", "eval", "--gt", args.gt, "--est", args.est, "--align", args.align,
                        "--max-diff", str(args.max_diff), "--json", tmp.name], check=True, stdout=subprocess.DEVNULL)
        got = json.load(open(tmp.name))
    ref = reference(args.gt, args.est, args.align, args.max_diff, distances)

    failures = []

    def cmp(name, a, b):
        ok = abs(a - b) <= max(1e-9, 1e-6 * abs(b))
        print(f"  {name:32s} sulvio {a:.12g}  reference {b:.12g}  {'ok' if ok else 'MISMATCH'}")
        if not ok:
            failures.append(name)

    print(f"{args.align}: {args.gt} vs {args.est}")
    cmp("pairs", got["pairs"], ref["pairs"])
    cmp("scale", got["alignment"]["scale"], ref["scale"])
    for k in ["ate_rmse_m", "ate_mean_m", "ate_median_m", "ate_std_m", "ate_min_m", "ate_max_m",
              "f2f_trans_rmse_cm", "f2f_rot_rmse_deg"]:
        cmp(k, got[k], ref[k])
    if len(got["rpe"]) != len(ref["rpe"]):
        failures.append("rpe count")
    for g, r in zip(got["rpe"], ref["rpe"]):
        d = r["distance_m"]
        cmp(f"rpe {d:g} m count", g["trans_m"]["count"], r["trans_m"]["count"])
        cmp(f"rpe {d:g} m trans rmse", g["trans_m"]["rmse"], r["trans_m"]["rmse"])
        cmp(f"rpe {d:g} m rot rmse", g["rot_deg"]["rmse"], r["rot_deg"]["rmse"])
    print(f"{len(failures)} mismatches" + (": " + ", ".join(failures) if failures else ""))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
