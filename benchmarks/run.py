"""Performance benchmarks, printed as ratios against a baseline measured in the same run.

1. Generation of the mini task's scenes against bare libsumo stepping of the same scenarios
   (same network, same demand, same steps, no subscriptions, no recording). Target: >= 0.5,
   i.e. camera, noise, visibility and writing cost no more than the simulation. Three ratios:
   ``full``: bare stepping / (recording + camera + visibility + noise + writing);
   ``annotation``: bare stepping / (bare stepping + camera + visibility + noise + writing), the
   target's own reading; ``with scenario``: the full ratio with SUMO's scenario building
   (netgenerate, randomTrips, duarouter) on both sides.
2. The paper metrics (MSE-D, MSE-P, SUM) over 100,000 windows against plain numpy computing the
   same MSE. Target: >= 0.5.
3. Full scoring of 100,000 windows (every metric, strata, 1,000 scene-bootstrap resamples).
4. highway-env generation against bare highway-env stepping of the same road (target >= 0.8), on
   the v1 mini task's road and on the v2 mini's (5 lanes, denser, a lane-keeping ego, trucks, ego inputs).
5. The Ray backend with 2 workers against 1 worker on 12 scenes, Ray start-up included (target >= 1.6x).
6. Peak memory of generating 4x more scenes (target: within 10% of the smaller run).
7. The float grid's share of generating one moving-camera scene (target <= 5%).
8. Where a v3 scene's scenario build goes: netgenerate (what reusing a map's network would save)
   against the seeded demand (randomTrips.py, duarouter), beside bare stepping.

Run: ``make bench`` (or ``python benchmarks/run.py``).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np


def bench_generation(n_scenes: int | None = None) -> dict[str, float]:
    from oostraj_bench.generators.scene_draws import scene_seed
    from oostraj_bench.generators.scene_tables import scene_tables
    from oostraj_bench.generators.task_config import parse_config
    from oostraj_bench.generators.sumo_grid import record, step_bare
    from oostraj_bench.generators.sumo_scenario import build_scenario
    from oostraj_bench.data.schema import table_from_columns
    from oostraj_bench.data.storage import parquet_bytes
    from oostraj_bench.data.tasks import read_task_config
    from oostraj_bench.evaluation.catalogue import default_registry

    cfg = parse_config(read_task_config(default_registry().get("synth-urban-static-mini")))
    n_scenes = n_scenes or cfg.task.n_scenes
    t = {"build": 0.0, "bare": 0.0, "record": 0.0, "annotate": 0.0}
    frames = 0
    # Scene 0 runs once untimed first, so that one-time costs (loading libsumo, first calls into
    # pyarrow's writer) fall on neither side: the figures are steady-state.
    for k, i in enumerate([0] + list(range(n_scenes))):
        seed = scene_seed(cfg.task.seed, i)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            files = build_scenario(cfg.sumo, seed, Path(tmp))
            t1 = time.perf_counter()
            step_bare(files, cfg.sumo, seed)
            t2 = time.perf_counter()
            rec = record(files, cfg.sumo, seed)
            t3 = time.perf_counter()
            cols = scene_tables(rec, cfg, f"s{i:04d}", seed)
            for kind in ("agents", "tracks", "cameras"):
                parquet_bytes(table_from_columns(kind, cols[kind]))
            t4 = time.perf_counter()
        if k == 0:
            continue
        for name, dt in zip(("build", "bare", "record", "annotate"), (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            t[name] += dt
        frames += rec.n_frames
    gen = t["record"] + t["annotate"]
    return {
        "scenes": n_scenes,
        "frames": frames,
        **{f"{k}_s": v for k, v in t.items()},
        "ratio_full": t["bare"] / gen,
        "ratio_annotation": t["bare"] / (t["bare"] + t["annotate"]),
        "ratio_with_scenario": (t["build"] + t["bare"]) / (t["build"] + gen),
    }


def bench_metrics(n: int = 100_000, T: int = 100) -> dict[str, float]:
    from oostraj_bench.evaluation import metrics as M

    rng = np.random.default_rng(0)
    true_o = rng.uniform(0, 1280, (n, T, 4)).astype(np.float32)
    true_f = rng.uniform(0, 1280, (n, T, 4)).astype(np.float32)
    den = true_o + rng.normal(0, 30, true_o.shape).astype(np.float32)
    fut = true_f + rng.normal(0, 30, true_f.shape).astype(np.float32)

    def plain():
        d = ((den.astype(np.float64) - true_o) ** 2).mean(axis=(1, 2)) / 2048.0
        p = ((np.concatenate([den, fut], 1).astype(np.float64) - np.concatenate([true_o, true_f], 1)) ** 2).mean(axis=(1, 2)) / 2048.0
        return d.mean(), p.mean(), (d + p).mean()

    def ours():
        d = M.mse_d(den, true_o)
        p = M.mse_p(den, fut, true_o, true_f)
        return d.mean(), p.mean(), (d + p).mean()

    def best(fn, k=3):
        ts = []
        for _ in range(k):
            t0 = time.perf_counter()
            out = fn()
            ts.append(time.perf_counter() - t0)
        return min(ts), out

    t_plain, a = best(plain)
    t_ours, b = best(ours)
    assert np.allclose(a, b, rtol=1e-9), (a, b)
    return {"windows": n, "numpy_s": t_plain, "ours_s": t_ours, "ratio": t_plain / t_ours}


def bench_scoring(n: int = 100_000, T: int = 100, n_scenes: int = 200) -> dict[str, float]:
    from oostraj_bench.evaluation.protocol import Prediction
    from oostraj_bench.evaluation.scoring import score
    from oostraj_bench.data.samples import Inputs, Truth

    rng = np.random.default_rng(1)
    box = rng.uniform(0, 1000, (n, 2 * T, 4)).astype(np.float32)
    box[..., 2:] = np.abs(box[..., 2:]) * 0.1 + 5
    pred = box + rng.normal(0, 20, box.shape).astype(np.float32)
    N = 2
    inputs = Inputs(
        target_sensor=np.zeros((n, T, 2), np.float32), target_sensor_nearest=np.zeros((n, T, 2), np.float32),
        target_type=rng.choice(np.array(["pedestrian", "vehicle"], dtype=object), n),
        context_sensor=np.zeros((n, N, T, 2), np.float32), context_box=np.zeros((n, N, T, 4), np.float32),
        context_mask=rng.random((n, N)) < 0.8, context_type=np.full((n, N), "pedestrian", dtype=object),
        dt=0.1, horizon=T, image_size=(1280, 720),
        window_id=np.array([f"{i:016x}" for i in range(n)], dtype=object),
    )
    truth = Truth(box_obs=box[:, :T], box_future=box[:, T:], world_obs=np.zeros((n, T, 2), np.float32),
                  world_future=np.zeros((n, T, 2), np.float32), camera_P=None,
                  reason=rng.choice(np.array(["fov", "range", "occlusion"], dtype=object), n),
                  noise_rms=rng.uniform(0, 6, n),
                  scene_id=np.array([f"s{i % n_scenes:04d}" for i in range(n)], dtype=object),
                  start=np.zeros(n, np.int64), target_id=np.array([str(i) for i in range(n)], dtype=object),
                  context_id=np.full((n, N), "", dtype=object))
    p = Prediction(pred[:, :T].astype(np.float64), pred[:, T:].astype(np.float64))
    t0 = time.perf_counter()
    score(p, inputs, truth, n_boot=1000)
    return {"windows": n, "scenes": n_scenes, "score_s": time.perf_counter() - t0}


def bench_highway(n_scenes: int = 2, task: str = "synth-highway-ego-mini") -> dict[str, float]:
    """Bare stepping against generation of ``n_scenes`` scenes of the highway ``task`` (its road,
    camera, ego inputs and noise): seconds, and their ratio."""
    from oostraj_bench.generators.highway import record_highway, step_bare_highway
    from oostraj_bench.generators.scene_draws import scene_seed
    from oostraj_bench.generators.scene_tables import scene_tables
    from oostraj_bench.generators.task_config import parse_config
    from oostraj_bench.data.schema import table_from_columns
    from oostraj_bench.data.storage import parquet_bytes
    from oostraj_bench.data.tasks import read_task_config
    from oostraj_bench.evaluation.catalogue import default_registry

    cfg = parse_config(read_task_config(default_registry().get(task)))
    bare = gen = 0.0
    for i in range(n_scenes):
        seed = scene_seed(cfg.task.seed, i)
        t0 = time.perf_counter()
        step_bare_highway(cfg.highway, seed)
        t1 = time.perf_counter()
        rec, ego = record_highway(cfg.highway, seed)
        cols = scene_tables(rec, cfg, f"s{i:04d}", seed, ego)
        for kind in ("agents", "tracks", "cameras"):
            parquet_bytes(table_from_columns(kind, cols[kind]))
        t2 = time.perf_counter()
        bare += t1 - t0
        gen += t2 - t1
    return {"scenes": n_scenes, "bare_s": bare, "generate_s": gen, "ratio": bare / gen}


def _mini_config(n_scenes: int) -> dict:
    from oostraj_bench.data.tasks import read_task_config
    from oostraj_bench.evaluation.catalogue import default_registry

    config = read_task_config(default_registry().get("synth-urban-static-mini"))
    config["task"]["n_scenes"] = n_scenes
    config["task"]["split_fractions"] = [0.5, 0.25, 0.25]
    return config


def bench_ray(n_scenes: int = 12) -> dict[str, float]:
    from oostraj_bench.generators.pipeline import generate

    times = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            generate(_mini_config(n_scenes), Path(tmp) / "d", workers=workers, progress=False, backend="ray")
            times[workers] = time.perf_counter() - t0
    return {"scenes": n_scenes, "one_s": times[1], "two_s": times[2], "speedup": times[1] / times[2]}


def bench_memory(small: int = 3, factor: int = 4) -> dict[str, float]:
    """Peak resident memory (VmHWM: ru_maxrss would inherit the benchmark's own peak) of a fresh
    process generating ``small`` and ``factor * small`` mini scenes with one worker."""
    import json
    import subprocess
    import sys

    code = (
        "import json, sys, tempfile\n"
        "from pathlib import Path\n"
        "from oostraj_bench.generators.pipeline import generate\n"
        "cfg = json.loads(sys.argv[1])\n"
        "with tempfile.TemporaryDirectory() as tmp:\n"
        "    generate(cfg, Path(tmp) / 'd', workers=1, progress=False)\n"
        "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM:')][0]\n"
        "print(int(hwm.split()[1]) / 1024.0)\n"
    )
    peak = {}
    for n in (small, small * factor):
        out = subprocess.run([sys.executable, "-c", code, json.dumps(_mini_config(n))], capture_output=True,
                             text=True, check=True)
        peak[n] = float(out.stdout.strip().splitlines()[-1])
    return {"small": small, "large": small * factor, "small_mb": peak[small], "large_mb": peak[small * factor],
            "growth": peak[small * factor] / peak[small] - 1.0}


def bench_float_grid(task: str = "synth-urban-ego-v2-mini") -> dict[str, float]:
    """The float grid's cost (issue 22: at most 5% of generation): one scene of ``task`` recorded,
    annotated and written as ``run_scene`` does, with the rounding of the recording and of every
    stored column timed apart (seconds, and their share of the whole)."""
    from oostraj_bench.data.float_grid import on_grid
    from oostraj_bench.data.schema import table_from_columns
    from oostraj_bench.data.storage import parquet_bytes
    from oostraj_bench.data.tasks import read_task_config
    from oostraj_bench.evaluation.catalogue import default_registry
    from oostraj_bench.generators.pipeline import draw_task
    from oostraj_bench.generators.scene_tables import scene_draw, scene_tables
    from oostraj_bench.generators.task_config import parse_config

    cfg, splits = draw_task(parse_config(read_task_config(default_registry().get(task))))
    index = int(splits["test"][0][1:])
    draw = scene_draw(cfg, index)
    sid = f"s{index:04d}"
    t0 = time.perf_counter()
    rec = cfg.source.record(cfg.scene, draw.sim_seed, sid)
    t1 = time.perf_counter()
    rec = rec.on_grid()
    t2 = time.perf_counter()
    cols = scene_tables(rec, cfg, sid, draw.sim_seed, draw=draw)
    t3 = time.perf_counter()
    cols = {k: on_grid(k, cols[k]) for k in ("agents", "tracks", "cameras")}
    t4 = time.perf_counter()
    for kind, c in cols.items():
        parquet_bytes(table_from_columns(kind, c))
    t5 = time.perf_counter()
    rounding = (t2 - t1) + (t4 - t3)
    return {"task": task, "generate_s": t5 - t0, "rounding_s": rounding, "share": rounding / (t5 - t0)}


def bench_scenario_build(task: str = "synth-urban-static-v3-mini", n_scenes: int = 3) -> dict[str, float]:
    """Where a v3 scene's scenario build goes (issue 24: build each map once and reuse it): for the
    first ``n_scenes`` scenes of ``task``, on their maps' networks, ``netgenerate`` alone
    (:func:`build_network`, what reusing a map's network would save per scene) against the whole
    build (:func:`build_scenario`: the network, then ``randomTrips.py`` for the four demand
    streams, ``duarouter`` routing the vehicles: seeded per scene, not reusable), and bare libsumo
    stepping of the built scenario (seconds, summed)."""
    import dataclasses

    from oostraj_bench.data.tasks import read_task_config
    from oostraj_bench.evaluation.catalogue import default_registry
    from oostraj_bench.generators.pipeline import draw_task
    from oostraj_bench.generators.scene_tables import scene_draw
    from oostraj_bench.generators.sumo_grid import step_bare
    from oostraj_bench.generators.sumo_scenario import build_network, build_scenario
    from oostraj_bench.generators.task_config import parse_config

    cfg, _ = draw_task(parse_config(read_task_config(default_registry().get(task))))
    t = {"network": 0.0, "build": 0.0, "bare": 0.0}
    for k, i in enumerate([0] + list(range(n_scenes))):   # scene 0 once untimed: one-time costs
        draw = scene_draw(cfg, i)
        scene = dataclasses.replace(cfg.scene, **draw.network) if draw.network else cfg.scene
        with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
            t0 = time.perf_counter()
            build_network(scene, draw.sim_seed, Path(a))
            t1 = time.perf_counter()
            files = build_scenario(scene, draw.sim_seed, Path(b))
            t2 = time.perf_counter()
            step_bare(files, scene, draw.sim_seed)
            t3 = time.perf_counter()
        if k:
            t["network"] += t1 - t0
            t["build"] += t2 - t1
            t["bare"] += t3 - t2
    return {"task": task, "scenes": n_scenes, **{f"{k}_s": v for k, v in t.items()},
            "network_share": t["network"] / t["build"]}


def main() -> None:
    b = bench_scenario_build()
    print(f"scenario    {b['scenes']} {b['task']} scenes: build {b['build_s']:.2f} s, of which netgenerate "
          f"{b['network_s']:.2f} s = {100 * b['network_share']:.1f}% (what reusing each map's network saves; "
          f"the rest is the seeded demand: randomTrips.py x4 and duarouter); bare libsumo stepping {b['bare_s']:.2f} s")
    g = bench_generation()
    print(f"generation  {g['scenes']} mini scenes, {g['frames']} frames: scenario build {g['build_s']:.2f} s, "
          f"bare libsumo stepping {g['bare_s']:.2f} s, recording {g['record_s']:.2f} s, camera + visibility + "
          f"noise + Parquet {g['annotate_s']:.2f} s")
    print(f"generation  ratio full           = {g['ratio_full']:.2f}  (target >= 0.5)")
    print(f"generation  ratio annotation     = {g['ratio_annotation']:.2f}  (target >= 0.5)")
    print(f"generation  ratio with scenario  = {g['ratio_with_scenario']:.2f}  (target >= 0.5)")
    m = bench_metrics()
    print(f"metrics     {m['windows']} windows: plain numpy {m['numpy_s']:.3f} s, oostraj_bench.evaluation.metrics {m['ours_s']:.3f} s, "
          f"ratio = {m['ratio']:.2f}  (target >= 0.5)")
    s = bench_scoring()
    print(f"scoring     {s['windows']} windows, {s['scenes']} scenes, all metrics + strata + 1000 bootstrap: {s['score_s']:.2f} s")
    h = bench_highway()
    print(f"highway     {h['scenes']} scenes: bare highway-env stepping {h['bare_s']:.2f} s, generation {h['generate_s']:.2f} s, "
          f"ratio = {h['ratio']:.2f}  (target >= 0.8)")
    h = bench_highway(task="synth-highway-ego-v2-mini")
    print(f"highway v2  {h['scenes']} synth-highway-ego-v2-mini scenes (5 lanes, trucks, ego inputs): bare highway-env "
          f"stepping {h['bare_s']:.2f} s, generation "
          f"{h['generate_s']:.2f} s, ratio = {h['ratio']:.2f}  (target >= 0.8)")
    f = bench_float_grid()
    print(f"float grid  one {f['task']} scene: generation {f['generate_s']:.2f} s, of which rounding to the float "
          f"grid {1000 * f['rounding_s']:.1f} ms = {100 * f['share']:.2f}%  (target <= 5%)")
    r = bench_ray()
    print(f"ray         {r['scenes']} mini scenes: 1 worker {r['one_s']:.1f} s, 2 workers {r['two_s']:.1f} s, "
          f"speedup = {r['speedup']:.2f}x  (target >= 1.6)")
    mem = bench_memory()
    print(f"memory      peak RSS generating {mem['small']} scenes {mem['small_mb']:.0f} MB, {mem['large']} scenes "
          f"{mem['large_mb']:.0f} MB: growth {100 * mem['growth']:+.1f}%  (target within 10%)")


if __name__ == "__main__":
    main()
