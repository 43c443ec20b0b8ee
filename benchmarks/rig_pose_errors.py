"""RigPose's camera against the true one, as README reports it: on a static camera the test
windows' position and heading errors, the SUM with the true heading or the true position put in,
and where its test SUM lies (by out-of-sight reason and context count); on a moving camera the
SUM with the true cameras put in for the observed frames, the future ones, or all.

Run:  python benchmarks/rig_pose_errors.py [--align] DATASET_DIR [DATASET_DIR ...]
(``--align``: RigPose with ``pose_solver = "align"``, the pose without the GLS refinement)
"""

from __future__ import annotations

import sys

import numpy as np

from oostraj_bench.baselines.rig_pose import RigPose
from oostraj_bench.baselines.rig_geometry import decompose_cameras, projections
from oostraj_bench.baselines.rig_pose_ego import moving_boxes
from oostraj_bench.evaluation import metrics as M
from oostraj_bench.evaluation.task_data import load_task
from oostraj_bench.evaluation.reference import predict_with_cameras


def _sums(den: np.ndarray, fut: np.ndarray, truth) -> np.ndarray:
    return M.mse_d(den, truth.box_obs) + M.mse_p(den, fut, truth.box_obs, truth.box_future)


def _static(model: RigPose, inputs, truth) -> None:
    pose = model.fit_poses(inputs)
    true = decompose_cameras(np.asarray(truth.camera_P[:, 0], np.float64))
    dpos = np.hypot(pose[:, 0] - true["x"], pose[:, 1] - true["y"])
    dyaw = np.degrees(np.abs((pose[:, 2] - true["yaw"] + np.pi) % (2 * np.pi) - np.pi))
    print(f"  camera position error m: median {np.nanmedian(dpos):.2f}, 90th {np.nanpercentile(dpos, 90):.2f}, "
          f"99th {np.nanpercentile(dpos, 99):.2f}")
    print(f"  camera heading error deg: median {np.nanmedian(dyaw):.2f}, 90th {np.nanpercentile(dyaw, 90):.2f}, "
          f"99th {np.nanpercentile(dyaw, 99):.2f}")
    L = inputs.target_sensor.shape[1] + inputs.horizon
    for name, use in (("the true heading", np.column_stack([pose[:, :2], true["yaw"]])),
                      ("the true position", np.column_stack([true["x"], true["y"], pose[:, 2]]))):
        use = np.where(np.isfinite(use), use, np.nanmedian(use, axis=0))
        P = np.broadcast_to(projections(use, model.K, model.height_m, model.pitch, model.roll)[:, None],
                            (len(use), L, 3, 4))
        p = predict_with_cameras(inputs, P, model.gps, model.q, model.motion)
        print(f"  with {name} put in: SUM {_sums(p.denoised_box, p.future_box, truth).mean():.3f}")


def _moving(model: RigPose, inputs, truth) -> None:
    T = inputs.target_sensor.shape[1]
    R, t = model.moving.cameras(inputs)
    Rt = np.linalg.inv(model.K) @ np.asarray(truth.camera_P, np.float64)          # [R | t] of the true cameras
    print(f"  mount {model.moving.rig}, timing {model.moving.timing}, smoother {model.moving.smoother} "
          f"(training SUM {model.moving.smoother_sums})")
    for name, frames in (("every", slice(None)), ("the observed", slice(None, T)), ("the future", slice(T, None))):
        R2, t2 = R.copy(), t.copy()
        R2[:, frames], t2[:, frames] = Rt[:, frames, :, :3], Rt[:, frames, :, 3]
        den, fut, _ = moving_boxes(inputs, R2, t2, model.K, model.gps, model.q, [model.motion], model.moving.smoother)
        print(f"  with {name} true camera put in: SUM {_sums(den, fut[0], truth).mean():.3f}")


def report(path: str, solver: str = "gls") -> None:
    """Fit RigPose (``pose_solver = solver``) on the dataset at ``path`` and print where its SUM comes from."""
    task = load_task(None, data=path, progress=False)
    model = RigPose(modes=1, pose_solver=solver)
    model.fit(task.train, task.val)
    inputs, truth = task.test.inputs, task.test.truth
    pred = model.predict(inputs)
    s = _sums(pred.denoised_box, pred.future_box, truth)
    print(f"{task.task}: {len(s)} test windows, SUM {s.mean():.3f} (median {np.median(s):.3f})")
    if model.moving is not None:
        _moving(model, inputs, truth)
        return
    print(f"  learned: GPS white {model.var_white:.2f} m^2, bias {model.var_bias:.2f} m^2 per axis; white scale "
          f"{model.white_scale:g} (training SUM {model.white_scale_sums}); reach {model.reach}")
    _static(model, inputs, truth)
    for name, labels in (("reason", truth.reason), ("n_context", inputs.context_mask.sum(1))):
        for v in sorted(set(labels.tolist())):
            sel = labels == v
            print(f"  {name}={v}: {sel.sum()} windows, SUM {s[sel].mean():.3f}, "
                  f"{100 * s[sel].sum() / s.sum():.0f}% of the total")


if __name__ == "__main__":
    args = sys.argv[1:]
    solver = "align" if "--align" in args else "gls"
    paths = [a for a in args if a != "--align"]
    if not paths:
        sys.exit("usage: python benchmarks/rig_pose_errors.py [--align] DATASET_DIR [DATASET_DIR ...]")
    for arg in paths:
        report(arg, solver)
