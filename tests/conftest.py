"""Shared fixtures: a tiny real SUMO task, and a hand-built dataset with known geometry."""

from __future__ import annotations

import os

if os.environ.get("PYTEST_XDIST_WORKER"):
    # Two test processes share the two cores (``make test`` runs ``pytest -n 2``): each keeps to
    # one intra-op thread of its own (torch's OpenMP pool, OpenBLAS), before numpy or torch is
    # imported, so that neither spins waiting on a core the other holds (a 2-thread torch fit
    # beside a busy process ran 6 times slower). The processes a test starts inherit it.
    for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import copy
from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.geometry.camera import box_corners, camera_from_pose, intrinsics, project_boxes
from oostraj_bench.data.schema import CAMERA_ROTATION, DatasetMeta, table_from_columns
from oostraj_bench.data.storage import Dataset, write_dataset

#: A task config small enough for the tests: 3 short SUMO scenes, short windows.
TINY_CONFIG = {
    "task": {"name": "tiny-test", "seed": 7, "n_scenes": 3, "split_fractions": [0.34, 0.33, 0.33]},
    "sumo": {"grid_number": 2, "grid_length": 100.0, "duration_s": 25.0, "warmup_s": 20.0,
             "pedestrian_period_s": 1.5, "vehicle_period_s": 2.0},
    "camera": {},
    "visibility": {"max_range_m": 50.0, "max_occlusion": 0.5},
    "noise": {"gps": {"sigma_white_m": 1.0, "sigma_bias_m": 1.5}},
    "windows": {"t_obs": 30, "t_pred": 20, "stride": 10, "max_context": 6, "min_context": 2},
}


@pytest.fixture(scope="session")
def tiny_config() -> dict:
    return copy.deepcopy(TINY_CONFIG)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real SUMO dataset (3 scenes), generated once for the session."""
    from oostraj_bench.generators.pipeline import generate

    out = tmp_path_factory.mktemp("tiny") / "data"
    generate(copy.deepcopy(TINY_CONFIG), out, workers=1, progress=False)
    return out


@pytest.fixture(scope="session")
def tiny_task(tiny_dataset: Path):
    """The tiny SUMO dataset's windows (``tiny-test``), cut once for the session."""
    from oostraj_bench.evaluation.task_data import load_task

    return load_task("tiny-test", data=tiny_dataset, progress=False)


def synthetic_dataset(path: Path, n_scenes: int = 3, n_frames: int = 60, noise_m: float = 0.0, seed: int = 0) -> Path:
    """A hand-built dataset with a known static camera and straight-line agents.

    Per scene: 4 pedestrians walking in view of the camera (visible), 1 walking outside the
    field of view to the right (never visible: an out-of-sight target), 1 behind the camera.
    Sensor = truth + Gaussian noise of ``noise_m``.
    """
    rng = np.random.default_rng(seed)
    K = intrinsics(500.0, 500.0, 640.0, 360.0)
    cam = camera_from_pose(K, np.array([0.0, 0.0, 5.0]), 0.0, np.radians(15.0), 0.0, 1280, 720)
    agents, tracks, cams = [], [], []
    starts = [(12, -3), (15, 2), (20, -5), (25, 4), (14, -14), (-10, 0)]
    vel = [(0.5, 0.3), (-0.3, 0.4), (0.4, -0.2), (0.2, 0.5), (0.3, -0.1), (0.5, 0.0)]
    t = np.arange(n_frames) * 0.1
    for s in range(n_scenes):
        sid = f"s{s:04d}"
        for a, ((x0, y0), (vx, vy)) in enumerate(zip(starts, vel)):
            aid = f"ped:{a}"
            x, y = x0 + vx * t, y0 + vy * t
            heading = np.full(n_frames, np.arctan2(vy, vx))
            box, _ = project_boxes(box_corners(x, y, heading, 0.3, 0.5, 1.7), cam.K, cam.R, cam.t)
            visible = np.full(n_frames, a < 4)
            agents.append({"scene_id": sid, "agent_id": aid, "type": "pedestrian", "length": 0.3, "width": 0.5, "height": 1.7})
            n = rng.normal(0, noise_m, (n_frames, 2)) if noise_m else np.zeros((n_frames, 2))
            tracks.append({
                "scene_id": np.full(n_frames, sid, dtype=object), "agent_id": np.full(n_frames, aid, dtype=object),
                "frame": np.arange(n_frames), "t": t, "world_x": x, "world_y": y, "heading": heading,
                "sensor_x": x + n[:, 0], "sensor_y": y + n[:, 1], "sensor_nearest_x": x + n[:, 0], "sensor_nearest_y": y + n[:, 1],
                "box_x": box[:, 0], "box_y": box[:, 1], "box_w": box[:, 2], "box_h": box[:, 3],
                "visible": visible, "in_image": visible.copy(), "occlusion": np.where(visible, 0.0, np.nan),
            })
        row = {"scene_id": [sid], "frame": [-1], "fx": [500.0], "fy": [500.0], "cx": [640.0], "cy": [360.0],
               "width": [1280], "height": [720]}
        for k, name in enumerate(CAMERA_ROTATION):
            row[name] = [cam.R.flat[k]]
        for k in range(3):
            row[f"t{k + 1}"] = [cam.t[k]]
        cams.append(row)

    def cat(rows, keys):
        return {k: np.concatenate([np.atleast_1d(np.asarray(r[k], dtype=object if isinstance(r[k], str) else None)) for r in rows]) for k in keys}

    ids = [f"s{s:04d}" for s in range(n_scenes)]
    meta = DatasetMeta(name="synthetic-test", source="sumo", source_version="test", hz=10.0,
                       splits={"train": ids[:1], "val": ids[1:2], "test": ids[2:]}, config={}, noise={},
                       camera_mode="static", created_with="tests", extra={"image_size": [1280, 720]})
    ds = Dataset(meta,
                 table_from_columns("agents", cat(agents, agents[0].keys())),
                 table_from_columns("tracks", cat(tracks, tracks[0].keys())),
                 table_from_columns("cameras", cat(cams, cams[0].keys())))
    write_dataset(path, ds)
    return path


@pytest.fixture()
def synth_path(tmp_path: Path) -> Path:
    return synthetic_dataset(tmp_path / "synth")


def meanbox_predictions_file(task, path: Path) -> Path:
    """A predictions file (``.npz``) of MeanBox fitted on ``task``'s training windows, for every
    test window: what a predictions-file submission hands in."""
    from oostraj_bench.baselines.constant import MeanBox

    model = MeanBox()
    model.fit(task.train)
    pred = model.predict(task.test.inputs)
    np.savez(path, task_hash=np.array(task.dataset.meta.content_hash),
             window_id=task.test.inputs.window_id.astype(str), denoised_box=pred.denoised_box,
             future_box=pred.future_box)
    return path
