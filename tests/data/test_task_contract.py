"""The contract every registered synthetic task keeps, on one test scene of its mini, planned and
run as :func:`generators.pipeline.generate` does (:func:`draw_task`, :func:`run_scene`):

* the scene is deterministic, on every CPU: run here and in fresh interpreters with numpy's and
  OpenCV's CPU dispatch as is, without AVX-512, and without AVX2 and AVX-512, its work files are
  the same bytes, and the bytes the published manifest (``identities.json``) holds for it; a task
  on the float grid keeps them also when every transcendental numpy function moves its result by
  an ulp (``scene_digests.py --ulp-jitter``: what another machine's math kernels do), checked in
  the same interpreter as the dispatch without AVX2 (bytes that hold under each perturbation
  hold under both, and one interpreter instead of two halves the suite's slowest work);
* its tables follow the schema;
* its cameras fit the camera mode: a static camera is one row of frame -1; a moving camera is one
  row per frame of the scene (its carrier's frames, every track on one of them), with the ego
  columns present and finite where the task gives models the carrier's own signals;
* it gives at least one window under the task's window spec, in the split it belongs to.

And the scene-source registry (:mod:`generators.sources`) is the pipeline's only list of
simulators: a source registered there alone is parsed, recorded, annotated and stored.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pytest

from oostraj_bench.generators import sources
from oostraj_bench.generators.pipeline import dataset_meta, draw_task
from oostraj_bench.generators.digests import metadata_digest
from oostraj_bench.generators.work_files import files_digest, work_files
from oostraj_bench.generators.scene_tables import run_scene
from oostraj_bench.generators.stored_config import normalized_config
from oostraj_bench.generators.task_config import GenerationConfig, parse_config
from oostraj_bench.generators.recorded import RecordedTracks
from oostraj_bench.infra.config import require
from oostraj_bench.infra.errors import ConfigError
from oostraj_bench.data.schema import OPTIONAL_CAMERAS, validate_table
from oostraj_bench.data.storage import Dataset, parquet_bytes
from oostraj_bench.data.tasks import read_task_config
from oostraj_bench.evaluation.catalogue import default_registry
from oostraj_bench.data.samples import window_spec
from oostraj_bench.data.windows import count_windows
from scene_digests import install_ulp_jitter

ROOT = Path(__file__).resolve().parents[2]
DIGESTS = Path(__file__).with_name("scene_digests.py")
MANIFEST = ROOT / "identities.json"

REGISTRY = default_registry()
#: Every current (not deprecated) synthetic task's mini (a real-data task has no producer). The
#: deprecated minis' bytes are frozen too: ``benchmarks/check_identities.py --minis`` regenerates
#: every mini, deprecated ones included, against the manifest (their scenes here would double the
#: suite's slowest test).
MINIS = sorted(t for t in REGISTRY.ids()
               if t.endswith("-mini") and REGISTRY.get(t).producer and not REGISTRY.get(t).deprecated)
KINDS = ("agents", "tracks", "cameras")


@dataclass(frozen=True)
class Scene:
    """One test scene of a task, run twice: its tables, buildings and simulator version per run."""

    task: str
    config: dict[str, Any]
    cfg: GenerationConfig
    splits: dict[str, list[str]]
    scene_id: str
    run: tuple[dict[str, pa.Table], list[list[float]], str]

    @property
    def tables(self) -> dict[str, pa.Table]:
        return self.run[0]

    @property
    def digest(self) -> str:
        """sha256 of the scene's work files, as ``scene_digests.py`` takes it."""
        return files_digest(work_files(self.scene_id, *self.run))


def _first_test_scene(task: str) -> Scene:
    config = read_task_config(REGISTRY.get(task))
    cfg, splits = draw_task(parse_config(config))
    scene_id = splits["test"][0]
    return Scene(task, config, cfg, splits, scene_id, run_scene(cfg, int(scene_id[1:])))


#: numpy's and OpenCV's CPU dispatch in each fresh interpreter: as is but without AVX-512, and
#: without AVX2 and AVX-512 (a feature this CPU lacks is already off, and OpenCV says so on stderr).
NO_AVX512 = {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
             "OPENCV_CPU_DISABLE": "AVX512F,AVX512-SKX,AVX512-CLX"}
NO_AVX2 = {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR",
           "OPENCV_CPU_DISABLE": "AVX,AVX2,FMA3,FP16,AVX_VNNI,AVX512F,AVX512-SKX,AVX512-CLX"}
#: Tasks on the float grid: they must also keep their bytes under ``--ulp-jitter``.
GRIDDED = [t for t in MINIS if parse_config(read_task_config(REGISTRY.get(t))).task.float_grid]


def _has_avx512() -> bool:
    """Whether numpy dispatches to AVX-512 kernels on this CPU."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__
    except ImportError:
        from numpy.core._multiarray_umath import __cpu_features__
    return bool(__cpu_features__.get("AVX512F"))


def _start(env: dict[str, str], args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(DIGESTS), *args], env={**os.environ, **env}, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _digests(proc: subprocess.Popen) -> dict[str, str]:
    out, err = proc.communicate(timeout=1200)
    assert proc.returncode == 0, err[-2000:]
    return json.loads(out)


@pytest.fixture(scope="module")
def dispatch_runs() -> dict[str, subprocess.Popen]:
    """The first test scene of every mini in fresh interpreters under each dispatch setting,
    started at once (they run beside this process's own runs; read with :func:`_digests`)."""
    # one interpreter for both perturbations where a mini is on the float grid (the bytes must
    # hold under each, so they must hold under both; half the suite's slowest work)
    procs = {"no AVX2, no AVX-512, ulp jitter": _start(NO_AVX2, ["--ulp-jitter", *GRIDDED])}
    plain = [t for t in MINIS if t not in GRIDDED]
    if plain:
        procs["no AVX2, no AVX-512"] = _start(NO_AVX2, plain)
    if _has_avx512():   # elsewhere it is the dispatch as is, which this process runs
        procs["no AVX-512"] = _start(NO_AVX512, MINIS)
    yield procs
    for p in procs.values():
        p.kill()
        p.wait()


@pytest.fixture(scope="module")
def dispatch_digests(dispatch_runs: dict[str, subprocess.Popen]) -> dict[str, dict[str, str]]:
    return {name: _digests(p) for name, p in dispatch_runs.items()}


@pytest.fixture(scope="module")
def manifest() -> dict:
    return json.loads(MANIFEST.read_text())


@pytest.fixture(scope="module", params=MINIS)
def scene(request: pytest.FixtureRequest, dispatch_runs: dict[str, subprocess.Popen]) -> Scene:
    return _first_test_scene(request.param)


def test_every_registered_source_has_a_mini() -> None:
    tasks = {t: parse_config(read_task_config(REGISTRY.get(t))).task.source for t in MINIS}
    assert set(tasks.values()) == set(sources.SOURCES), tasks


def test_the_scene_is_the_same_bytes_on_every_cpu(scene: Scene, dispatch_digests: dict[str, dict[str, str]],
                                                   manifest: dict) -> None:
    here = scene.digest
    published = manifest["tasks"][scene.task]["first_test_scene"]
    assert here == published, (f"{scene.task} {scene.scene_id}: its bytes moved from the published manifest "
                               "(identities.json); see README 'Identities' for how to update it")
    settings = [setting for setting, digests in dispatch_digests.items() if scene.task in digests]
    assert settings, f"{scene.task}: run under no other dispatch"
    for setting in settings:
        assert dispatch_digests[setting][scene.task] == here, f"{scene.task} {scene.scene_id}: other bytes with {setting}"


SYNTHETIC = [t for t in REGISTRY.registration_order() if REGISTRY.get(t).producer]


@pytest.mark.parametrize("task", SYNTHETIC)
def test_the_stored_metadata_is_the_published_one(task: str, manifest: dict) -> None:
    """The other half of the identity (the stored config, splits, noise, ...) of every registered
    synthetic task, full ones too, is the published one: a new config key that changed what
    ``dataset.json`` stores would move every identity."""
    assert metadata_digest(read_task_config(REGISTRY.get(task))) == manifest["tasks"][task]["metadata"], task


def test_the_manifest_lists_every_registered_task(manifest: dict) -> None:
    assert set(manifest["tasks"]) == set(REGISTRY.ids())
    for t in SYNTHETIC:
        h = manifest["tasks"][t]["content_hash"]
        assert h is None or (len(h) == 64 and int(h, 16) >= 0), t


def test_the_moving_camera_tasks_are_on_the_float_grid() -> None:
    moving = [t for t in MINIS if parse_config(read_task_config(REGISTRY.get(t))).camera.mode == "ego"]
    assert moving and set(moving) <= set(GRIDDED)


def test_ulp_jitter_moves_the_bytes_of_a_task_off_the_grid(monkeypatch: pytest.MonkeyPatch) -> None:
    """The jitter is a real perturbation: a task that predates the grid (its bytes happen not to
    move with x86 dispatch) gives other bytes under it."""
    task = "synth-urban-static-v2-mini"
    assert task not in GRIDDED
    before = _first_test_scene(task).digest
    install_ulp_jitter(monkeypatch.setattr)
    assert _first_test_scene(task).digest != before


def test_the_tables_follow_the_schema(scene: Scene) -> None:
    for kind in KINDS:
        validate_table(scene.tables[kind], kind, f"{scene.task} {scene.scene_id} {kind}")
    tracks, agents = scene.tables["tracks"], scene.tables["agents"]
    assert tracks.num_rows > 0
    assert set(tracks["agent_id"].to_pylist()) <= set(agents["agent_id"].to_pylist())
    assert set(tracks["scene_id"].to_pylist()) == {scene.scene_id}


def test_the_cameras_fit_the_camera_mode(scene: Scene) -> None:
    cameras, tracks, cam = scene.tables["cameras"], scene.tables["tracks"], scene.cfg.camera
    frames = cameras["frame"].to_numpy()
    ego = [c for c in OPTIONAL_CAMERAS if c in cameras.column_names]
    if cam.mode == "static":
        assert frames.tolist() == [-1] and not ego
        return
    track_frames = np.unique(tracks["frame"].to_numpy())
    assert len(frames) >= scene.cfg.windows.t_obs + scene.cfg.windows.t_pred
    assert (np.diff(frames) == 1).all(), "one row per frame: every frame of the scene once, in order"
    assert np.isin(track_frames, frames).all() and track_frames.min() == frames[0] and track_frames.max() == frames[-1]
    carrier = cam.carrier or None
    if carrier is not None:
        assert carrier not in tracks["agent_id"].to_pylist() and carrier not in scene.tables["agents"]["agent_id"].to_pylist()
    if not cam.ego_inputs:
        assert not ego
        return
    assert set(ego) == set(OPTIONAL_CAMERAS)
    for name in ego:
        col = cameras[name]
        values = col.combine_chunks().flatten() if pa.types.is_list(col.type) else col
        v = values.to_numpy(zero_copy_only=False)
        assert v.size >= cameras.num_rows and np.isfinite(v).all(), name


def test_the_scene_has_a_window(scene: Scene) -> None:
    full = normalized_config(scene.cfg, scene.config)
    tables, buildings, version = scene.run
    split = next(k for k, ids in scene.splits.items() if scene.scene_id in ids)
    one = {k: [scene.scene_id] if k == split else [] for k in ("train", "val", "test")}
    meta = dataset_meta(scene.cfg, full, one, {scene.scene_id: {"buildings": buildings, "version": version}})
    n = count_windows(Dataset(meta, **tables), split, window_spec(scene.config), scene.cfg.task.seed)
    assert n > 0, f"{scene.task}: {split} scene {scene.scene_id} has no window"


# --- a source registered alone: the pipeline has no other list of simulators -------------------


@dataclass(frozen=True)
class ToyConfig:
    """A straight road: ``n_cars`` cars 10 m apart at ``speed_mps``, ``duration_s`` at ``step_s``."""

    n_cars: int = 4
    speed_mps: float = 10.0
    duration_s: float = 3.0
    step_s: float = 0.1

    def __post_init__(self) -> None:
        require(2 <= self.n_cars <= 100, "toy.n_cars", "an integer in [2, 100]", self.n_cars)
        require(0.01 <= self.step_s <= 1.0, "toy.step_s", "a step in [0.01, 1] s", self.step_s)


def record_toy(cfg: ToyConfig, seed: int, scene_id: str) -> RecordedTracks:
    """Every car on every frame; car 0 (the rearmost) carries the camera."""
    n, F = cfg.n_cars, int(round(cfg.duration_s / cfg.step_s))
    lane = np.random.default_rng(seed).integers(0, 2, n) * 3.5
    t = np.arange(F) * cfg.step_s
    return RecordedTracks(
        agent_id=np.array([f"veh:{i}" for i in range(n)]), agent_type=np.full(n, "vehicle"),
        length=np.full(n, 4.5), width=np.full(n, 1.8), height=np.full(n, 1.5),
        row_agent=np.repeat(np.arange(n, dtype=np.int32), F), row_frame=np.tile(np.arange(F, dtype=np.int32), n),
        x=(10.0 * np.arange(n)[:, None] + cfg.speed_mps * t[None, :]).ravel(), y=np.repeat(lane, F),
        heading=np.zeros(n * F), n_frames=F, sumo_version="toy 1", junctions=np.zeros((0, 2)), carrier=0)


TOY = sources.SceneSource("toy", "toy", ToyConfig, record_toy, camera_modes=("ego",), buildings=False)
TOY_TASK = {"task": {"name": "toy", "n_scenes": 3, "source": "toy"}, "camera": {"mode": "ego"},
            "toy": {"n_cars": 5}, "windows": {"t_obs": 10, "t_pred": 10, "stride": 5, "min_context": 1}}


@pytest.fixture()
def toy_registered(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sources, "SOURCES", sources._registry(*sources.SOURCES.values(), TOY))


def test_a_source_registered_alone_runs_through_the_pipeline(toy_registered: None) -> None:
    cfg, splits = draw_task(parse_config(TOY_TASK))
    assert cfg.scene == ToyConfig(n_cars=5) and cfg.step_s == 0.1 and cfg.sumo is None and cfg.highway is None
    assert normalized_config(cfg, TOY_TASK)["toy"] == dataclasses.asdict(ToyConfig(n_cars=5))
    tables, _, version = run_scene(cfg, 0)
    for kind in KINDS:
        validate_table(tables[kind], kind, f"toy {kind}")
    assert version == "toy 1" and tables["cameras"].num_rows == 30
    assert "veh:0" not in tables["agents"]["agent_id"].to_pylist(), "the source's carrier leaves the agents"


def test_a_source_brings_its_own_rules(toy_registered: None) -> None:
    with pytest.raises(ConfigError, match=r"^camera\.mode: expected 'ego' for task\.source = 'toy', got 'static'$"):
        parse_config({**TOY_TASK, "camera": {"mode": "static"}})
    with pytest.raises(ConfigError, match=r"^buildings\.enabled: expected false for task\.source = 'toy'"):
        parse_config({**TOY_TASK, "buildings": {"enabled": True}})
    with pytest.raises(ConfigError, match=r"^toy\.n_cars: expected an integer in \[2, 100\], got 1$"):
        parse_config({**TOY_TASK, "toy": {"n_cars": 1}})
    with pytest.raises(ConfigError, match=r"^toy\.lanes: unknown key"):
        parse_config({**TOY_TASK, "toy": {"lanes": 2}})
    with pytest.raises(ConfigError, match=r"^sumo: this table is for another source than task\.source = 'toy'$"):
        parse_config({**TOY_TASK, "sumo": {}})
    with pytest.raises(ConfigError, match=r"^toy: this table is for another source than task\.source = 'sumo'$"):
        parse_config({**TOY_TASK, "task": {"name": "t", "n_scenes": 3}, "camera": {}})


def test_task_source_lists_the_registry() -> None:
    with pytest.raises(ConfigError, match=r"^task\.source: expected one of \('sumo', 'highway-env'\), got 'carla'$"):
        parse_config({"task": {"name": "t", "n_scenes": 3, "source": "carla"}})
    with pytest.raises(ConfigError, match=r"^toy: unknown table \(expected one of: buildings, camera, highway, noise, "
                       r"sumo, task, visibility, windows\)$"):
        parse_config(TOY_TASK)
    with pytest.raises(ValueError, match="unique"):
        sources._registry(*sources.SOURCES.values(), dataclasses.replace(TOY, table="sumo"))
