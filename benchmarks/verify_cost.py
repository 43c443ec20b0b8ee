"""What checking a record costs (issue 25): ``verify`` of a deterministic baseline's record against
its ``evaluate`` (target: ratio <= 1.0, plus the comparison's own time), and the predictions'
digest against the rest of an evaluation (target: under 2%).

On the mini task (``synth-urban-static-v3-mini``, generated into a temporary directory unless
``--data`` is given), for each model of ``--models`` (default CalibratedPinhole and RigPose, the
cheap refits a maintainer runs), ``--repeats`` times alternately:

- ``evaluate``: :func:`oostraj_bench.evaluation.harness.evaluate_and_write` (fit, predict with the
  per-window check, score with 1,000 bootstrap resamples, write);
- ``verify``: :func:`oostraj_bench.evaluation.verify.verify_record` of that record (the refit and
  scoring again, then the comparison of every figure);
- the digest alone: :func:`oostraj_bench.evaluation.digests.prediction_digest` of the prediction.

Printed: the medians and the ratios ``verify / evaluate`` and ``digest / (evaluate - digest)``.
The task is loaded once, outside the timings (both commands load it alike).

Run: ``python benchmarks/verify_cost.py [--data DIR] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

MODELS = ("baselines.calibrated:CalibratedPinhole", "baselines.rig_pose:RigPose")
TASK = "synth-urban-static-v3-mini"
#: verify re-runs what evaluate ran, then compares: at most the same time (plus noise).
VERIFY_TARGET = 1.0
#: The digest's share of an evaluation.
DIGEST_TARGET = 0.02


def bench(data: Path, models: tuple[str, ...], repeats: int) -> dict[str, dict[str, float]]:
    """Median seconds of evaluate, verify and the digest per model, and their ratios."""
    from oostraj_bench.evaluation.digests import prediction_digest
    from oostraj_bench.evaluation.fitting import fit_model
    from oostraj_bench.evaluation.harness import evaluate_and_write
    from oostraj_bench.evaluation.task_data import load_task
    from oostraj_bench.evaluation.verify import compare_records, verify_record

    task = load_task(TASK, data=data, progress=False)
    out: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for model in models:
            ev, ve, dg, cm = [], [], [], []
            fitted, _ = fit_model(task, model)
            pred = fitted.predict(task.test.inputs)
            for r in range(repeats):
                t0 = time.perf_counter()
                rec, path = evaluate_and_write(task, model, Path(tmp) / f"r{r}")
                ev.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                verdict = verify_record(task, rec, path)
                ve.append(time.perf_counter() - t0)
                assert verdict.ok(1e-12, 0.0, exact=True), verdict
                t0 = time.perf_counter()
                prediction_digest(pred, task.test.inputs.window_id)
                dg.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                compare_records(rec, rec)
                cm.append(time.perf_counter() - t0)
            e, v, d, c = (float(np.median(x)) for x in (ev, ve, dg, cm))
            out[model] = {"evaluate_s": e, "verify_s": v, "digest_s": d, "compare_s": c, "verify_ratio": v / e,
                          "digest_share": d / max(e - d, 1e-9), "windows": len(task.test)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", help=f"a dataset of {TASK} (default: generate one)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--models", default=",".join(MODELS))
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(args.data) if args.data else Path(tmp) / "mini"
        if not args.data:
            exe = Path(sys.executable).with_name("oostraj")
            subprocess.run([str(exe), "generate", TASK, "--out", str(data), "--workers", "2", "--no-progress"],
                           check=True, stdout=subprocess.DEVNULL)
        res = bench(data, tuple(args.models.split(",")), args.repeats)
    for model, r in res.items():
        v_ok = "met" if r["verify_ratio"] <= VERIFY_TARGET * 1.05 else "MISSED"
        d_ok = "met" if r["digest_share"] <= DIGEST_TARGET else "MISSED"
        print(f"verify      {model} on {TASK} ({r['windows']} test windows): evaluate {r['evaluate_s']:.2f} s, "
              f"verify {r['verify_s']:.2f} s, ratio = {r['verify_ratio']:.2f} (target <= {VERIFY_TARGET:.1f}, "
              f"within 5% noise: {v_ok}); of verify, the comparison of every figure {r['compare_s'] * 1000:.0f} ms")
        print(f"digest      {model}: {r['digest_s'] * 1000:.1f} ms, {100 * r['digest_share']:.2f}% of the rest of "
              f"evaluate (target < {100 * DIGEST_TARGET:.0f}%: {d_ok})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
