"""What RigRefine's learned refinement does, as README reports it: on a static v3 task, each
window's camera heading error before (the geometry, WindowRigPose) and after the network's turn,
on the test windows and on training windows (the scenes its fit saw), the test SUM of both by
window and by scene, and a figure (``docs/refine.png``): the heading errors' distributions and
each test scene's SUM before against after.

Run:  python benchmarks/refine_errors.py DATASET_DIR --checkpoint DIR [--train-windows 3000]
      [--out docs/refine.png]
(``--checkpoint``: a kept RigRefine fit of that task, e.g.
``leaderboard/checkpoints/synth-urban-static-v3/RigRefine``.)
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import torch

from oostraj_bench.baselines.rig_geometry import decompose_cameras
from oostraj_bench.baselines.rig_refine import SHRINKS
from oostraj_bench.data.samples import take_windows
from oostraj_bench.evaluation import metrics as M
from oostraj_bench.evaluation.fitting import load_checkpoint
from oostraj_bench.evaluation.scoring import scored_future
from oostraj_bench.evaluation.task_data import load_task
from oostraj_bench.infra.atomic import save_figure_atomic


def _sums(pred, truth) -> np.ndarray:
    fut = scored_future(pred)
    return M.mse_d(pred.denoised_box, truth.box_obs) + M.mse_p(pred.denoised_box, fut, truth.box_obs, truth.box_future)


def _headings(model, inputs, truth) -> tuple[np.ndarray, np.ndarray, object]:
    """(B,) the geometric and the refined camera heading's error against the true camera, rad,
    and the windows' features (reused below: casting them is the slow part)."""
    f = model.features(inputs)
    yaw = np.where(f.valid, f.pose[:, 2], np.nan)
    true = decompose_cameras(np.asarray(truth.camera_P[:, 0], np.float64))["yaw"]
    wrap = lambda a: np.abs(np.angle(np.exp(1j * a)))   # noqa: E731
    return wrap(yaw - true), wrap(yaw - model.turns(f) - true), f


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset")
    ap.add_argument("--checkpoint", required=True, help="a kept RigRefine fit of the task")
    ap.add_argument("--train-windows", type=int, default=3000, help="training windows to measure in-sample")
    ap.add_argument("--out", default="docs/refine.png")
    args = ap.parse_args(argv)
    task = load_task(None, data=args.dataset, progress=False)
    model, meta = load_checkpoint(task, args.checkpoint)
    print(f"{task.task}: {len(task.test)} test windows; the fit's cross-fit: {model.crossfit}")
    rng = np.random.default_rng(0)
    idx = np.sort(rng.choice(len(task.train), min(args.train_windows, len(task.train)), replace=False))
    heads = {"training windows (scenes the fit saw)": _headings(model, take_windows(task.train.inputs, idx),
                                                                take_windows(task.train.truth, idx))[:2]}
    t0 = time.perf_counter()
    inp, truth = task.test.inputs, task.test.truth
    before, after, f = _headings(model, inp, truth)
    heads["test windows (held-out maps)"] = (before, after)
    refined = _sums(model.predict(inp), truth)
    shrink, model.shrink = model.shrink, 0.0
    geo = model.predict(inp)
    geometry = _sums(geo, truth)
    model.shrink = shrink
    print(f"  the test split twice (refined, geometry): {time.perf_counter() - t0:.0f} s")
    for name, (before, after) in heads.items():
        print(f"  {name}: heading error deg, geometry -> refined: median {np.degrees(np.nanmedian(before)):.2f} -> "
              f"{np.degrees(np.nanmedian(after)):.2f}, rms {np.degrees(np.sqrt(np.nanmean(before ** 2))):.2f} -> "
              f"{np.degrees(np.sqrt(np.nanmean(after ** 2))):.2f}; windows nearer the true heading "
              f"{100 * np.nanmean(after < before):.1f}%")
    scenes = np.asarray(truth.scene_id).astype(str)
    names = sorted(set(scenes.tolist()))
    by_g = np.array([geometry[scenes == s].mean() for s in names])
    by_r = np.array([refined[scenes == s].mean() for s in names])
    # how much of the geometry's error is one per scene: each test scene's boxes moved sideways
    # by that scene's median horizontal error (an oracle: it reads the test truth)
    geo_fut = scored_future(geo)
    err = np.concatenate([truth.box_obs - geo.denoised_box, truth.box_future - geo_fut], axis=1)[..., 0]
    den, fut = geo.denoised_box.astype(np.float64).copy(), geo_fut.astype(np.float64).copy()
    for s in sorted(set(scenes.tolist())):
        sel = scenes == s
        shift = np.median(err[sel])
        den[sel, :, 0] += shift
        fut[sel, :, 0] += shift
    oracle = M.mse_d(den, truth.box_obs) + M.mse_p(den, fut, truth.box_obs, truth.box_future)
    print(f"  the geometry with each test scene's median horizontal error taken off (an oracle): SUM {oracle.mean():.3f}")
    # the test SUM at every shrinkage the cross-fit chose among, beside its held-out scenes' score
    obs, future = np.nan_to_num(truth.box_obs.astype(np.float32)), np.nan_to_num(truth.box_future.astype(np.float32))
    line = []
    for a in SHRINKS:
        model.shrink = a
        d, p, lg = model._val_scores(f, obs, future, torch.device("cpu"))
        lg = lg.copy()
        lg[:, 0] += model.primary_bias
        per = d + p[np.arange(len(d)), lg.argmax(1)]
        per = np.where(f.valid, per, geometry)          # a window without a pose: the fallback box
        held = model.crossfit.get("best_by_shrink", {}).get(f"{a:g}")
        line.append(f"{a:g}: test {per.mean():.3f}" + (f" (cross-fit {held:.3f})" if held is not None else ""))
    model.shrink = shrink
    print("  SUM by the corrections' shrinkage: " + "; ".join(line))
    vs = np.asarray(task.val.truth.scene_id).astype(str)
    counts = np.sort(np.unique(vs, return_counts=True)[1])[::-1]
    print(f"  the val split: {len(counts)} scenes, {100 * counts[:5].sum() / counts.sum():.0f}% of its windows in 5 of them")
    print(f"  test SUM geometry {geometry.mean():.3f} -> refined {refined.mean():.3f} (median {np.median(geometry):.3f} -> "
          f"{np.median(refined):.3f}); windows better {100 * np.mean(refined < geometry):.1f}%, scenes better "
          f"{np.sum(by_r < by_g)} of {len(names)}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10.5, 3.8))
    for (name, (before, after)), colour in zip(heads.items(), ("tab:green", "tab:blue")):
        for e, style, label in ((before, "--", "geometry"), (after, "-", "refined")):
            x = np.sort(np.degrees(e[np.isfinite(e)]))
            ax.plot(x, np.arange(1, len(x) + 1) / len(x), style, color=colour, lw=1.6, label=f"{name}: {label}")
    ax.set_xscale("log")
    ax.set_xlim(0.05, 90)
    ax.set_xlabel("camera heading error (deg)")
    ax.set_ylabel("share of windows within")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("the network's turn of the camera", fontsize=10)
    lo, hi = min(by_g.min(), by_r.min()) * 0.8, max(by_g.max(), by_r.max()) * 1.2
    bx.plot([lo, hi], [lo, hi], color="0.6", lw=1)
    bx.scatter(by_g, by_r, s=14, color="tab:blue")
    bx.set_xscale("log")
    bx.set_yscale("log")
    bx.set_xlabel("test scene's mean SUM: geometry (WindowRigPose)")
    bx.set_ylabel("refined (RigRefine)")
    bx.grid(alpha=0.3, which="both")
    bx.set_title(f"{len(names)} test scenes; below the line: the refinement helps", fontsize=10)
    fig.suptitle(f"{task.task}: RigRefine against its geometric start", fontsize=10)
    fig.tight_layout()
    print(f"wrote {save_figure_atomic(fig, args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
