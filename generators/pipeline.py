"""The generation pipeline: scenes -> camera, visibility, sensor noise -> one dataset on disk.

Each scene is an independent simulation with its own seed, recorded by the task's scene source
(:mod:`generators.sources`: SUMO, highway-env), so scenes of different splits never share frames;
:func:`scene_tables` annotates it through the steps of :mod:`generators.annotate`. Scenes run in
worker processes (libsumo allows one simulation per process) and are assembled in scene order,
so the dataset's bytes do not depend on the number of workers.
The dataset directory is written atomically: a failed run leaves nothing behind.

Faults: one ``generate`` at a time writes a given ``out`` (an exclusive lock beside it); worker
processes die with the process that started them (kill -9 included), SIGTERM unwinds through
the normal cleanup, and every temporary is named after its owner's pid, so that what a killed
run could not remove is swept by the next one.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import signal
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from oostraj_bench.infra.provenance import created_with
from oostraj_bench.geometry.camera_separation import closest
from oostraj_bench.infra.names import synthetic_scene_id
from oostraj_bench.infra.errors import ConfigError, DataError
from oostraj_bench.infra.progress import progress_bar
from oostraj_bench.data.schema import DatasetMeta
from oostraj_bench.infra.atomic import check_replaceable, occupied, sweep_stale
from oostraj_bench.data.storage import Dataset, is_dataset_dir, write_dataset_streaming
from oostraj_bench.data.tasks import held_out_test_seed
from oostraj_bench.data.samples import window_spec
from oostraj_bench.data.samples import WindowSpec
from oostraj_bench.data.windows import check_task_windows, count_windows

from oostraj_bench.generators.output_lock import exclusive_output
from oostraj_bench.generators.workers import sweep_scene_temporaries
from oostraj_bench.infra.processes import Terminated, received_signals, sigterm_unwinds

from oostraj_bench.generators.maps import draw_maps
from oostraj_bench.generators.scene_draws import grid_centre, draw_scenes
from oostraj_bench.generators.backends import BACKENDS, run_local, run_ray
from oostraj_bench.generators.stored_config import noise_config, normalized_config
from oostraj_bench.generators.task_config import GenerationConfig, parse_config
from oostraj_bench.generators.work_files import open_work, part_path, scene_finished, work_dir, work_stamp


def split_scenes(scene_ids: list[str], fractions: tuple[float, ...]) -> dict[str, list[str]]:
    """Assign scenes to train/val/test in order by fractions, at least one scene per split."""
    n = len(scene_ids)
    f = np.asarray(fractions, dtype=np.float64) / np.sum(fractions)
    n_val = max(1, int(round(f[1] * n)))
    n_test = max(1, int(round(f[2] * n)))
    n_train = n - n_val - n_test
    if n_train < 1:
        raise ConfigError(f"task.n_scenes: {n} scenes cannot fill three splits with fractions {tuple(fractions)}")
    return {"train": scene_ids[:n_train], "val": scene_ids[n_train:n_train + n_val],
            "test": scene_ids[n_train + n_val:]}


def generate(config: dict[str, Any], out: Path, workers: int = 1, progress: bool = True, overwrite: bool = False,
             backend: str = "local", ray_address: str | None = None) -> str:
    """Generate the dataset of a synthetic task config into ``out``; return its content hash.

    Scenes stream through a work directory beside ``out`` (:func:`work_dir`): each finished scene
    is kept there, so a killed run resumes where it stopped when started again with the same
    config, and never leaves a partial dataset at ``out``. The dataset is then written scene by
    scene (memory does not grow with the number of scenes) and the work directory removed.

    One run at a time writes ``out`` (:func:`exclusive_output`; a second one is refused). SIGTERM
    stops the run through the same cleanup as an error (workers stopped, temporaries removed,
    finished scenes kept) and exits with status 143; workers end with this process even when it
    is killed, and temporaries a killed run left are removed by the next one.

    Args:
        config: the parsed task TOML (see ``generators/configs``).
        out: the dataset directory to create (atomically).
        workers: worker processes; the result does not depend on it.
        progress: show a progress bar on stderr.
        overwrite: replace an existing dataset at ``out`` (and a work directory of another config).
        backend: ``local`` (worker processes) or ``ray`` (Ray tasks: on the cluster that
            ``ray_address`` names, else on a loopback-only local Ray with ``workers`` CPUs);
            the bytes do not depend on it.

    A held-out test seed in the environment (:func:`oostraj_bench.data.tasks.held_out_test_seed`)
    redraws the test scenes; the dataset records only that one was used
    (``extra.held_out_test``), never the seed. A dataset whose test split has no eligible window
    under the task's window spec is refused in one line naming the task before anything is
    written (:func:`check_test_windows`), and the work directory is removed.
    """
    cfg = parse_config(config)
    test_seed = held_out_test_seed()
    if test_seed is not None and test_seed == cfg.task.seed:
        raise ConfigError("OOSTRAJ_TEST_SEED: equals the task's public seed (task.seed); a held-out seed must differ")
    out = Path(out)
    if workers < 1:
        raise ConfigError(f"--workers: expected an integer >= 1, got {workers}")
    if backend not in BACKENDS:
        raise ConfigError(f"--backend: expected one of {BACKENDS}, got {backend!r}")
    with sigterm_unwinds((signal.SIGTERM, signal.SIGINT)), exclusive_output(out):
        try:
            return _generate_locked(cfg, config, out, workers, progress, overwrite, backend, test_seed, ray_address)
        except SystemExit as exc:
            if not isinstance(exc, Terminated) and not received_signals:
                raise
            signum = exc.signum if isinstance(exc, Terminated) else received_signals[-1]
            print(f"oostraj: generate stopped by signal {signum}; finished scenes are kept in "
                  f"{work_dir(out)} (run again to resume)", file=sys.stderr)
            raise Terminated(signum) from None
        finally:
            sweep_scene_temporaries()


def camera_separation(cfg: GenerationConfig) -> dict[str, Any] | None:
    """The closest val/test pole to a training pole of a drawn task (``cfg.scenes``), in the
    street grid's frame under its quarter turns, as ``dataset.json`` keeps it (``extra``): the
    stored cameras are in per-scene frames where the world is transformed, so this is the only
    place the figure can come from. None where the poles are not drawn up front."""
    poles = {p.split: [] for p in cfg.scenes}
    for p in cfg.scenes:
        if p.pole is not None:
            poles[p.split].append((p.index, p.pole))
    train = poles.get("train", [])
    other = poles.get("val", []) + poles.get("test", [])
    if not train or not other:
        return None
    cam = cfg.camera
    rule = (cam.min_separation_m, cam.min_separation_deg) if cam.separated else ()
    sep = closest(np.array([q for _, q in other]), np.array([q for _, q in train]), *rule, centre=grid_centre(cfg))
    return {"distance_m": round(sep.distance_m, 3), "yaw_deg": round(sep.yaw_deg, 3),
            "scene": synthetic_scene_id(other[sep.index][0]), "training_scene": synthetic_scene_id(train[sep.other][0]),
            "rule_m": cam.min_separation_m, "rule_deg": cam.min_separation_deg,
            "frame": "street grid, under its quarter turns"}


def check_test_windows(meta: DatasetMeta, work: Path, spec: WindowSpec, seed: int) -> None:
    """Refuse the dataset about to be written from ``work`` when its test split has no window
    under ``spec``: a one-line DataError naming the task
    (:func:`oostraj_bench.data.windows.check_task_windows`).

    Scene by scene, stopping at the first test scene with a window, so that memory stays that of
    one scene: whether a scene has a window does not depend on the others (windows never span
    scenes, and a seeded greedy leak-free pass keeps at least one window wherever one has enough
    context on its own). Only where none has one is the whole test split checked, for the message.
    """
    def tables(ids: list[str]) -> dict[str, pa.Table]:
        return {kind: pa.concat_tables([pq.read_table(part_path(work, sid, kind)) for sid in ids])
                for kind in ("agents", "tracks", "cameras")}

    test = meta.splits["test"]
    for sid in test:
        one = dataclasses.replace(meta, splits={"train": [], "val": [], "test": [sid]})
        if count_windows(Dataset(one, **tables([sid])), "test", spec, seed) > 0:
            return
    check_task_windows(Dataset(meta, **tables(test)), spec, seed)


def draw_task(cfg: GenerationConfig, test_seed: int | None = None) -> tuple[GenerationConfig, dict[str, list[str]]]:
    """The task's scene ids ``sNNNN`` split into train/val/test (:func:`split_scenes`), and ``cfg``
    with every scene's draw made (:func:`generators.scene_draws.draw_scenes`; ``test_seed``: a
    held-out seed that redraws the test scenes), as :func:`generate` runs them."""
    scene_ids = [synthetic_scene_id(i) for i in range(cfg.task.n_scenes)]
    splits = split_scenes(scene_ids, cfg.task.split_fractions)
    by_index = {k: [scene_ids.index(s) for s in v] for k, v in splits.items()}
    maps, scene_map = ((), None)
    if cfg.sumo is not None and cfg.sumo.maps:
        maps, scene_map = draw_maps(cfg.sumo, cfg.task.seed, by_index, test_seed)
    draws = draw_scenes(cfg, by_index, test_seed, maps, scene_map)
    return dataclasses.replace(cfg, scenes=draws, maps=maps), splits


def dataset_meta(cfg: GenerationConfig, full: dict[str, Any], splits: dict[str, list[str]],
                 summaries: dict[str, dict[str, Any]], held_out: bool = False) -> DatasetMeta:
    """The ``dataset.json`` of a drawn task ``cfg`` (:func:`draw_task`) whose stored config is
    ``full`` (:func:`normalized_config`), from its scenes' summaries (scene id -> ``buildings``
    (B, 5) and simulator ``version``, in scene order; the first scene's version is the dataset's).
    ``held_out``: its test scenes come from a held-out seed (recorded, never the seed)."""
    extra: dict[str, Any] = {"image_size": [cfg.camera.width, cfg.camera.height]}
    if cfg.buildings.enabled:
        extra["buildings"] = {sid: sm["buildings"] for sid, sm in summaries.items()}
    separation = None if cfg.maps else camera_separation(cfg)
    if separation is not None:
        extra["camera_separation"] = separation
    if cfg.maps:
        on = {m.index: [synthetic_scene_id(d.index) for d in cfg.scenes if d.map_index == m.index] for m in cfg.maps}
        extra["maps"] = {m.map_id: m.summary(on[m.index]) for m in cfg.maps}
    if held_out:
        extra["held_out_test"] = True
    return DatasetMeta(
        name=cfg.task.name,
        source=cfg.task.source,
        source_version=next(iter(summaries.values()))["version"],
        hz=1.0 / cfg.step_s,
        splits=splits,
        config=full,
        noise=noise_config(cfg),
        camera_mode=cfg.camera.mode,
        created_with=created_with(),
        extra=extra,
    )


def _generate_locked(cfg: GenerationConfig, config: dict[str, Any], out: Path, workers: int, progress: bool,
                     overwrite: bool, backend: str, test_seed: int | None = None,
                     ray_address: str | None = None) -> str:
    """:func:`generate` once ``out`` is locked."""
    sweep_scene_temporaries()
    for target in (out, work_dir(out)):   # what writers of them killed mid-way left
        sweep_stale(target)
    if occupied(out) and not overwrite:
        raise ConfigError(f"--out {out}: already exists (remove it or pass --overwrite)")
    if overwrite:
        check_replaceable(out, is_dataset_dir, "a dataset")
    full = normalized_config(cfg, config)
    n = cfg.task.n_scenes
    cfg, splits = draw_task(cfg, test_seed)
    scene_ids = [synthetic_scene_id(i) for i in range(n)]
    work = open_work(out, work_stamp(full, cfg), overwrite)
    todo = [i for i, sid in enumerate(scene_ids) if not scene_finished(work, sid)]
    if 0 < len(todo) < n or (not todo and n):
        print(f"oostraj: resuming {cfg.task.name}: {n - len(todo)} of {n} scenes already done in {work}",
              file=sys.stderr)
    bar = progress_bar(total=n, desc=f"generate {cfg.task.name}", unit="scene", enabled=progress)
    bar.update(n - len(todo))
    try:
        if todo:
            if backend == "ray":
                run_ray(cfg, todo, work, workers, bar, ray_address)
            else:
                run_local(cfg, todo, work, workers, bar)
    finally:
        bar.close()
    summaries = {sid: json.loads((work / f"{sid}.json").read_text()) for sid in scene_ids}
    meta = dataset_meta(cfg, full, splits, summaries, held_out=test_seed is not None)

    def parts(kind: str):
        return (pq.read_table(part_path(work, sid, kind)) for sid in scene_ids)

    try:
        check_test_windows(meta, work, window_spec(config), cfg.task.seed)
    except DataError as exc:
        shutil.rmtree(work, ignore_errors=True)   # its scenes cannot make this task: nothing is left
        if cfg.sensor == "gps" and cfg.gps.phone_share < 1.0:   # the likeliest key to blame, named
            raise DataError(f"noise.gps.phone_share: {cfg.gps.phone_share:g} of the pedestrians with a phone "
                            f"(targets and context agents need one) leaves no window: {exc}") from None
        raise
    digest = write_dataset_streaming(out, meta, parts, overwrite=overwrite)
    shutil.rmtree(work, ignore_errors=True)
    return digest
