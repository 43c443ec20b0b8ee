"""The cost of the per-window protocol's batch-invariance check on an evaluation of the default
OOSTraj (``baselines.learned:OOSTraj`` with ``baselines/configs/oostraj_demo.toml``) on the mini
task. Target (issue 11): the check adds at most 10% to the evaluation.

The model is fitted once; then, on the same fitted model, alternately (``--repeats`` times each):

- *without* the check: ``predict`` on the test windows, validation, scoring (1,000 bootstrap
  resamples), as the harness did before the check;
- *with* it: :func:`oostraj_bench.evaluation.per_window.predict_per_window` (a deep copy of the model, the
  shuffled full ``predict``, un-shuffling, the sampled windows predicted alone one after the
  other), validation, the same scoring.

An evaluation is the fit plus one of these, so the ratio printed is ``(fit + with) / (fit +
without)`` (medians over the repeats); the ratio without the fit (what an evaluation from a
checkpoint pays) is printed too. On a shared machine the end-to-end difference is within the
noise of the full ``predict``, so the ratios are also given from the check's own parts, timed
alone: ``(fit + without + deep copy + singles) / (fit + without)``.

Run: ``python benchmarks/batch_check.py [--data DIR]`` (without ``--data`` the mini task is
generated into a temporary directory first, about 15 s).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
MODEL = "baselines.learned:OOSTraj"
CONFIG = REPO / "baselines" / "configs" / "oostraj_demo.toml"
TARGET = 1.10


def _without_check(task, model, spec: str, n_boot: int) -> float:
    from oostraj_bench.evaluation.task_data import read_only
    from oostraj_bench.evaluation.protocol import validate_prediction
    from oostraj_bench.evaluation.scoring import score

    t0 = time.perf_counter()
    pred = validate_prediction(model.predict(read_only(task.test.inputs)), task.test.inputs, spec)
    score(pred, task.test.inputs, task.test.truth, n_boot=n_boot)
    return time.perf_counter() - t0


def _with_check(task, model, spec: str, n_boot: int) -> tuple[float, dict]:
    from oostraj_bench.evaluation.per_window import predict_per_window
    from oostraj_bench.evaluation.scoring import score

    t0 = time.perf_counter()
    pred, _, protocol = predict_per_window(model, spec, task.test.inputs, 0, task.dataset.meta.content_hash)
    score(pred, task.test.inputs, task.test.truth, n_boot=n_boot)
    return time.perf_counter() - t0, protocol


def bench(data: Path, repeats: int = 5, n_boot: int = 1000) -> dict[str, float]:
    """The timings (seconds) and ratios of one benchmark run on the dataset ``data``."""
    from oostraj_bench.infra.config import load_config_file
    from oostraj_bench.evaluation.fitting import fit_model
    from oostraj_bench.evaluation.task_data import load_task

    task = load_task(None, data=data, progress=False)
    config = {**load_config_file(CONFIG), "progress": False}
    model, timing = fit_model(task, MODEL, config, seed=0)
    fit = timing["fit_wall_s"]
    _without_check(task, model, MODEL, n_boot)  # warm-up (first calls into torch, the scorer)
    plain, checked, copy_s, check_s, diff = [], [], [], [], 0.0
    for _ in range(repeats):
        plain.append(_without_check(task, model, MODEL, n_boot))
        t, protocol = _with_check(task, model, MODEL, n_boot)
        checked.append(t)
        check_s.append(protocol["check_wall_s"])
        diff = max(diff, protocol["max_batch_diff_px"])
        t0 = time.perf_counter()
        import copy

        copy.deepcopy(model)
        copy_s.append(time.perf_counter() - t0)
    p, c = float(np.median(plain)), float(np.median(checked))
    return {"test_windows": len(task.test), "batch_checked": protocol["batch_checked"], "fit_s": fit,
            "predict_score_s": p, "with_check_s": c, "singles_s": float(np.median(check_s)),
            "deepcopy_s": float(np.median(copy_s)), "max_batch_diff_px": diff,
            "ratio": (fit + c) / (fit + p), "ratio_no_fit": c / p,
            "ratio_parts": (fit + p + float(np.median(copy_s)) + float(np.median(check_s))) / (fit + p),
            "ratio_parts_no_fit": (p + float(np.median(copy_s)) + float(np.median(check_s))) / p}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", help="a dataset of synth-urban-static-mini (default: generate one)")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(args.data) if args.data else Path(tmp) / "mini"
        if not args.data:
            exe = Path(sys.executable).with_name("oostraj")
            subprocess.run([str(exe), "generate", "synth-urban-static-mini", "--out", str(data), "--workers", "2",
                            "--no-progress"], check=True, stdout=subprocess.DEVNULL)
        r = bench(data, args.repeats)
    print(f"batch-invariance check, {MODEL} ({CONFIG.name}), {r['test_windows']} test windows, "
          f"{r['batch_checked']} predicted alone:")
    print(f"  fit {r['fit_s']:.1f} s; predict + score {r['predict_score_s']:.3f} s without the check, "
          f"{r['with_check_s']:.3f} s with it (deep copy {r['deepcopy_s'] * 1000:.1f} ms, singles "
          f"{r['singles_s']:.3f} s); largest difference {r['max_batch_diff_px']:.2g} px")
    verdict = "met" if max(r["ratio"], r["ratio_parts"]) <= TARGET else "MISSED"
    print(f"  evaluation with / without the check: {r['ratio']:.3f} end to end, {r['ratio_parts']:.3f} from the "
          f"check's parts (target <= {TARGET:.2f}: {verdict}); from a checkpoint (no fit): {r['ratio_no_fit']:.2f} "
          f"end to end, {r['ratio_parts_no_fit']:.2f} from the parts")
    return 0


if __name__ == "__main__":
    sys.exit(main())
