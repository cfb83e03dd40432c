#!/usr/bin/env python3
"""Run `sulvio imu-check` on the bundled real V1_02 IMU and ground truth: the JSON has the documented
keys, sensor.yaml alone is far from chi2(9), the fitted model predicts the held-out intervals; then a
ground truth with a NaN in it is refused with its file and line, and an IMU csv without a sensor.yaml
beside it is refused by name."""
import json, os, shutil, subprocess, sys, tempfile

sulvio, data = sys.argv[1], sys.argv[2]
imu = os.path.join(data, "euroc", "V1_02_imu_gt", "imu0.csv")
gt = os.path.join(data, "euroc", "V1_02_imu_gt", "groundtruth.csv")
yaml = os.path.join(data, "euroc", "calibration", "mav0", "imu0", "sensor.yaml")
with tempfile.TemporaryDirectory() as tmp:
    out = os.path.join(tmp, "imu.json")
    subprocess.run([sulvio, "-q", "imu-check", "--imu", imu, "--gt", gt, "--imu-yaml", yaml, "--json", out], check=True)
    j = json.load(open(out))
    for key in ["noise", "model", "fold_a_model", "fold_b_model", "converged", "intervals"]:
        assert key in j, f"missing key {key}"
    assert [round(i["length_s"], 3) for i in j["intervals"]] == [0.05, 0.1, 0.25, 0.5, 1.0]
    half = j["intervals"][3]
    assert half["yaml"]["count"] >= 70 and half["yaml"]["mean"] > 100, half["yaml"]
    assert j["converged"] == 1
    for i in j["intervals"]:
        assert abs(i["mean_dt_s"] - i["length_s"]) < 0.002, i
        for fold in ["held_out_a", "held_out_b"]:
            h = i[fold]
            assert h["count"] >= 15 and abs(h["mean"] - 9) < 3 * h["sem"] + 0.25 * 9, (fold, i)
    assert j["model"]["accel_rate_m_s2"] < 0.05 and j["model"]["gyro_rate_rad_s"] < 2.5e-3, j["model"]

    bad = os.path.join(tmp, "gt_nan.csv")
    rows = open(gt).read().splitlines()
    rows[5] = rows[5].replace(rows[5].split(",")[9], "nan", 1)
    open(bad, "w").write("\n".join(rows) + "\n")
    r = subprocess.run([sulvio, "imu-check", "--imu", imu, "--gt", bad, "--imu-yaml", yaml], capture_output=True, text=True)
    assert r.returncode != 0 and "gt_nan.csv:6" in r.stderr, r.stderr

    r = subprocess.run([sulvio, "imu-check", "--imu", imu, "--gt", gt, "--imu-yaml", yaml, "--fit", "reference"], capture_output=True, text=True)
    assert r.returncode != 0 and "--gyro-rate" in r.stderr, r.stderr

    lone = os.path.join(tmp, "imu0.csv")
    shutil.copy(imu, lone)
    r = subprocess.run([sulvio, "imu-check", "--imu", lone, "--gt", gt], capture_output=True, text=True)
    assert r.returncode != 0 and os.path.join(tmp, "sensor.yaml") in r.stderr, r.stderr
print("ok")
