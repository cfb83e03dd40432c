#!/usr/bin/env python3
"""The euroc preset's auto-exposure, alone: how often it steps, and how often a step is undone at the
next update, for a controller rate, over many rooms (no rendering).

  exposure_model.py [--rooms N] [--frames F] [--rate R ...] [--drift A] [--saturated S ...] [--seed S]

The model is the simulator's (tools/sim/simulation.cpp, Simulation::exposure_gains): the light drifts
as 1 + A (0.7 sin(2 pi t / 10 s + p0) + 0.3 sin(2 pi t / 3.7 s + p1)) with random phases, each frame's
brightness jitters (the light's 0.06%, cam0's own 0.02%, cam1's 0.10%: the preset of format_version 9;
since version 10 cam1's own is 0.047% and the vehicle body's flicker, 1.75% on the few percent of
the image it covers, takes the rest, which this model does not place), every 3rd frame the
controller moves its continuous exposure by `rate` times the log error of the frame it meters, and
the sensor applies that exposure rounded to steps of 1.6% on a grid offset per room. Counted like
`sulvio track`: a step is a change of the applied exposure; it is undone when the opposite step comes
3 frames before or after it. The real V1_01 frames of the realism table (73): 2.8 and 6.9 steps per
100 frames in cam0 and cam1, 6 of their 7 steps undone.

--saturated S: a share S of the metered pixels is clipped at 255 DN (the metering is the clipped
mean, settled at the target of 146 DN). Those pixels do not answer a change of exposure or
brightness, so the metered log error is (1 - 255 S / 146) times that of an unclipped room, and so is
the controller's loop gain. The real frames saturate 10.6% (cam0) and 11.0% (cam1).

Every configuration (rate, saturated share, camera) draws the same rooms. Until 2026-12-24 one random
stream served them in turn, so that a figure depended on the arguments before it: the figures quoted
on 2026-12-18 (docs/simulator.md, tools/sim/simulation.cpp: 3.1 and 5.7 steps per 100 frames, 0.86
and 0.91 undone at rate 1.5; 1.0 and 1.5 steps, 0.40 and 0.55 undone at 0.6) are now 3.18 and 5.78,
0.87 and 0.91; 0.97 and 1.59, 0.40 and 0.58.
"""
import argparse
import numpy as np


def room(rng, rate, jitter_cam, drift, frames, step=0.016, update=3, jitter_light=0.0006, dt=0.05, period=10.0, saturated=0.0, mean_dn=146.0):
    t = np.arange(frames) * dt
    p0, p1 = rng.uniform(0, 2 * np.pi, 2)
    light = np.log1p(drift * (0.7 * np.sin(2 * np.pi * t / period + p0) + 0.3 * np.sin(2 * np.pi * t / (0.37 * period) + p1)))
    jitter = rng.normal(0, jitter_light, frames) + rng.normal(0, jitter_cam, frames)
    q, offset = np.log1p(step), rng.uniform()
    applied = lambda x: q * (np.round(x / q - offset) + offset)
    x = -light[0]  # the continuous exposure, log, settled on the first frame
    g = applied(x)
    gains = []
    for f in range(frames):
        gains.append(g)
        if (f + 1) % update:
            continue
        # The log error of frame f, metered at gain g; clipped pixels do not answer.
        x += rate * (1.0 - 255.0 * saturated / mean_dn) * (-x - light[f] - jitter[f])
        g = applied(x)
    change = np.round(np.diff(gains) / q).astype(int)
    at = [(i, np.sign(c)) for i, c in enumerate(change) if c]
    undone = sum(any(j == i + update or j + update == i for j, s2 in at if s2 == -s) for i, s in at)
    return len(at), undone


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rooms", type=int, default=3000)
    ap.add_argument("--frames", type=int, default=73)
    ap.add_argument("--rate", type=float, nargs="+", default=[0.6, 1.0, 1.5])
    ap.add_argument("--drift", type=float, default=0.005, help="the light's relative amplitude (the preset's gain_amplitude)")
    ap.add_argument("--saturated", type=float, nargs="+", default=[0.0], help="share of the metered pixels clipped at 255 DN")
    ap.add_argument("--seed", type=int, default=5)
    a = ap.parse_args()
    for sat in a.saturated:
        if not 0.0 <= sat < 146.0 / 255.0:
            ap.error("--saturated %g: a share in [0, %.3f) (at or above it the clipped pixels alone exceed the 146 DN target)" % (sat, 146.0 / 255.0))
    print("rate  saturated  camera  steps per 100 frames  share undone")
    for sat in a.saturated:
        for rate in a.rate:
            for k, (cam, jitter) in enumerate((("cam0", 0.0002), ("cam1", 0.001))):
                # The same rooms for every rate and saturated share (one stream per camera): the figures
                # do not depend on the order of the arguments, and their differences are not sampling noise.
                rng = np.random.default_rng([a.seed, k])
                r = np.array([room(rng, rate, jitter, a.drift, a.frames, saturated=sat) for _ in range(a.rooms)])
                steps, undone = r[:, 0].sum(), r[:, 1].sum()
                print("%4.2f  %9.3f  %-6s  %20.2f  %12.2f" % (rate, sat, cam, 100.0 * steps / (a.rooms * (a.frames - 1)), undone / max(1, steps)))


if __name__ == "__main__":
    main()
