"""Study (issue 11): held-out error against the truth versus the number of poses, for a 6R and
a 7R arm with measurement noise and an unmodelled backlash-like error, comparing the plain
least-squares fit of every identifiable parameter with the MAP fit (default prior) and the
model chosen by cross-validation (``level="auto"``).

    python bench/study_calibration.py [--seeds 4] [--out docs/calibration_study.md]

The truth is the nominal arm perturbed by kinchain.calibration.perturb's defaults (1 mm, 0.5°,
encoder offsets 0.5°); measurements are tool positions (a tracker; ``--full-pose`` for poses)
with σ = 0.1 mm (0.1 mrad), and joint 2
carries a backlash of ±0.5 mrad whose sign follows a random approach direction (unmodelled:
no kinematic parameter can absorb it). The held-out error is the RMS tool-position error
against the true (backlash-free) model over 500 random configurations.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "calibration"))

from calib_robots import ur_like

import kinchain.robots
from kinchain.calibration import calibrate, perturb, select_model
from kinchain.calibration.model import as_model
from kinchain.calibration.simulate import random_configurations, simulate_measurements

SIGMA_POS, SIGMA_ROT, BACKLASH = 1e-4, 1e-4, 5e-4
SIZES = (12, 20, 40, 80, 200)


def measure(true, q, rng, full_pose=False):
    """Measurements at encoder values q of the true arm whose joint 2 lags by ±BACKLASH."""
    lag = np.zeros_like(q)
    lag[:, 1] = BACKLASH * rng.choice([-1.0, 1.0], len(q))
    m = simulate_measurements(true, q + lag, sigma_pos=SIGMA_POS, sigma_rot=SIGMA_ROT, seed=int(rng.integers(1 << 30)),
                              position_only=not full_pose)
    from kinchain.calibration import Measurements

    return Measurements(q=q, position=m.position, rotation=m.rotation, sigma_pos=m.sigma_pos, sigma_rot=m.sigma_rot)


def held_out(true, model, q):
    return float(np.sqrt(np.mean(np.sum((true.fk(q)[:, :3, 3] - model.fk(q)[:, :3, 3]) ** 2, axis=1))))


def run(arm, name, seeds, auto, full_pose=False):
    nominal = as_model(arm)
    rows = []
    for n in SIZES:
        errs = {"least squares": [], "MAP (default prior)": [], "auto (CV)": []}
        for seed in range(seeds):
            rng = np.random.default_rng(1000 * seed + n)
            true, _ = perturb(nominal, seed=seed)
            q = random_configurations(nominal, n, rng, margin=0.05)
            meas = measure(true, q, rng, full_pose)
            qh = random_configurations(nominal, 500, rng, margin=0.05)
            ls = calibrate(nominal, meas, checks=False)
            mp = calibrate(nominal, meas, prior="default", checks=False)
            errs["least squares"].append(held_out(true, ls.model, qh))
            errs["MAP (default prior)"].append(held_out(true, mp.model, qh))
            if auto:
                sel = select_model(nominal, meas, k=5, repeats=1, checks=False)
                au = calibrate(nominal, meas, checks=False, **sel.choice)
                errs["auto (CV)"].append(held_out(true, au.model, qh))
        rows.append((n, {k: float(np.mean(v)) * 1e3 for k, v in errs.items() if v}))
        print(name, n, rows[-1][1], flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--no-auto", action="store_true")
    ap.add_argument("--full-pose", action="store_true", help="measure full poses instead of positions")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    t0 = time.time()
    out = ["| arm | poses | least squares [mm] | MAP, default prior [mm] | auto (CV) [mm] |", "|---|---|---|---|---|"]
    for arm, name in ((ur_like(), "6R (UR-like)"), (kinchain.robots.panda(), "7R (Panda)")):
        for n, e in run(arm, name, args.seeds, not args.no_auto, args.full_pose):
            auto = f"{e['auto (CV)']:.3f}" if "auto (CV)" in e else "-"
            out.append(f"| {name} | {n} | {e['least squares']:.3f} | {e['MAP (default prior)']:.3f} | {auto} |")
    text = "\n".join(out) + f"\n\n({args.seeds} seeds per cell, {time.time() - t0:.0f} s)\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
