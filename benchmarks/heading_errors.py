"""Where a static camera's pose goes wrong, as README reports it: on a static v3 task's test
windows, each kept model's camera heading error against the true camera, the rig's gross failures,
the GPS misfit's calibration (the heading's predicted standard deviation against its realised
error) and the test SUM; a figure of the heading errors' distributions (``docs/heading.png``).

Run:  python benchmarks/heading_errors.py DATASET_DIR --checkpoint DIR [--checkpoint DIR ...]
      [--out docs/heading.png]
(each ``--checkpoint``: a kept RigPose/WindowRigPose fit of that task, e.g.
``leaderboard/checkpoints/synth-urban-static-v3/WindowRigPose``; the true heading with each
model's position and rig is scored too: what is left when the heading is right.)
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from oostraj_bench.baselines.pose_gls import shared_pose_covariance
from oostraj_bench.baselines.rig_geometry import decompose_cameras
from oostraj_bench.evaluation import metrics as M
from oostraj_bench.evaluation.fitting import load_checkpoint
from oostraj_bench.evaluation.task_data import load_task
from oostraj_bench.infra.atomic import save_figure_atomic


def _sums(pred, truth) -> np.ndarray:
    fut = pred.future_box if pred.future_box.ndim == 3 else pred.future_box[:, 0]
    return M.mse_d(pred.denoised_box, truth.box_obs) + M.mse_p(pred.denoised_box, fut, truth.box_obs, truth.box_future)


def _predict(model, inputs, pose: np.ndarray, rig: tuple):
    missing = ~np.isfinite(pose).all(1)
    pose = np.where(missing[:, None], 0.0, pose)
    pred = model._predict_static(inputs, pose, rig)
    return model._fallback(pred, inputs, missing) if missing.any() else pred


def _heading_sd(model, inputs, pose: np.ndarray, rig: tuple) -> np.ndarray:
    """(B,) the heading's standard deviation (rad) that the pose fit's own covariance gives."""
    cov = shared_pose_covariance(model._gls_groups(inputs, rig), pose, *model.gls_covariances())
    return np.sqrt(np.maximum(cov[:, 2, 2], 0.0))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset")
    ap.add_argument("--checkpoint", action="append", required=True, help="a kept fit of the task (repeatable)")
    ap.add_argument("--out", default="docs/heading.png")
    args = ap.parse_args(argv)
    task = load_task(None, data=args.dataset, progress=False)
    inp, truth = task.test.inputs, task.test.truth
    cams = decompose_cameras(np.asarray(truth.camera_P[:, 0], np.float64))
    true_rig = np.column_stack([cams["z"], cams["pitch"], cams["roll"]])
    print(f"{task.task}: {len(inp)} test windows")
    errs = {}
    for ck in args.checkpoint:
        model, meta = load_checkpoint(task, ck)
        name = Path(ck).name
        t0 = time.perf_counter()
        pose, rig = model.window_cameras(inp)
        secs = time.perf_counter() - t0
        rig = tuple(np.broadcast_to(np.asarray(v, np.float64), (len(pose),)).copy() for v in rig)
        err = np.abs(np.angle(np.exp(1j * (pose[:, 2] - cams["yaw"]))))
        errs[name] = err
        gross = np.abs(np.column_stack(rig)[:, 0] - true_rig[:, 0]) > 2.0
        sd = _heading_sd(model, inp, pose, rig)
        z = err / sd
        s = _sums(_predict(model, inp, pose, rig), truth)
        right = pose.copy()
        right[:, 2] = cams["yaw"]
        s_true = _sums(_predict(model, inp, right, rig), truth)
        print(f"  {name} ({meta.config or 'default config'}): the cameras {secs:.0f} s; "
              f"{int(np.isnan(err).sum())} windows without a pose (their type's mean box)\n"
              f"    heading error deg: median {np.degrees(np.nanmedian(err)):.2f}, 90th {np.degrees(np.nanpercentile(err, 90)):.2f}, "
              f"rms {np.degrees(np.sqrt(np.nanmean(err ** 2))):.2f}; mount height off by > 2 m in {100 * gross.mean():.2f}% of windows\n"
              f"    the fit's own heading sd deg: median {np.degrees(np.nanmedian(sd)):.2f}; median |error / sd| "
              f"{np.nanmedian(z):.2f} (0.67 where the fit knows its error), windows beyond 4 sd {100 * np.nanmean(z > 4):.1f}%\n"
              f"    test SUM {s.mean():.3f} (median {np.median(s):.3f}); with the true heading {s_true.mean():.3f}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for (name, e), colour in zip(errs.items(), ("0.45", "tab:blue", "tab:orange", "tab:green")):
        x = np.sort(np.degrees(e[np.isfinite(e)]))
        ax.plot(x, np.arange(1, len(x) + 1) / len(x), color=colour, lw=1.8, label=name)
    ax.set_xscale("log")
    ax.set_xlim(0.05, 90)
    ax.set_xlabel("camera heading error (deg)")
    ax.set_ylabel("share of test windows within")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(f"{task.task}: each test window's camera heading", fontsize=10)
    fig.tight_layout()
    print(f"wrote {save_figure_atomic(fig, args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
