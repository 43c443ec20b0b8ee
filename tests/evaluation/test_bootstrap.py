"""The scene-level (cluster) bootstrap against values known independently: the exact quantiles of
the bootstrap distribution of clusters with constant values, a slow explicit loop over the same
draws, and the scoring path on a dataset with three test scenes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.evaluation.bootstrap import cluster_bootstrap


def _explicit(values: np.ndarray, clusters: np.ndarray, n_boot: int, seed: int, level: float) -> tuple[float, float]:
    """The percentile interval by hand: draw S scene indices per resample (the same generator
    calls as the library: ``integers(0, S, (n_boot, S))`` over the sorted scene labels), gather
    the windows of the drawn scenes one by one, average their finite values."""
    labels = sorted({str(c) for c in clusters})
    members = [np.flatnonzero(np.asarray(clusters).astype(str) == lab) for lab in labels]
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, len(labels), size=(n_boot, len(labels)))
    means = []
    for row in draws:
        v = np.concatenate([values[members[j]] for j in row])
        v = v[np.isfinite(v)]
        if v.size:
            means.append(v.mean())
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(np.array(means), [a, 1.0 - a])
    return float(lo), float(hi)


# Three scenes of 50 windows each with constant values 0, 10 and 100. A resample draws 3 scenes
# with replacement, so its mean is (10 n_b + 100 n_c) / 3 with multinomial (n_a, n_b, n_c):
# P(mean = 0) = P(mean = 100) = 1/27 = 3.7% and P(mean = 10/3) = P(mean = 70) = 3/27. The 2.5% and
# 97.5% quantiles are therefore 0 and 100 exactly; the 5% and 95% quantiles 10/3 and 70 (2,000
# resamples put the empirical fractions within 0.5 percentage points of these).
CONST = np.repeat([0.0, 10.0, 100.0], 50)
CONST_SCENES = np.repeat(["s_a", "s_b", "s_c"], 50)


def test_interval_of_constant_scenes_is_the_exact_quantile_of_scene_draws() -> None:
    (e95,) = cluster_bootstrap(CONST, CONST_SCENES, n_boot=2000, seed=0)
    assert e95.mean == pytest.approx(110.0 / 3.0) and e95.n_scenes == 3 and e95.n_windows == 150
    assert e95.lo == pytest.approx(0.0, abs=1e-9) and e95.hi == pytest.approx(100.0, abs=1e-9)
    (e90,) = cluster_bootstrap(CONST, CONST_SCENES, n_boot=2000, seed=0, level=0.90)
    assert e90.lo == pytest.approx(10.0 / 3.0, abs=1e-9) and e90.hi == pytest.approx(70.0, abs=1e-9)
    # a resampling by window would put the interval within a few units of the mean
    (by_window,) = cluster_bootstrap(CONST, np.arange(150), n_boot=2000, seed=0)
    assert by_window.hi - by_window.lo < 0.3 * (e95.hi - e95.lo)


def test_every_scene_is_drawn_and_the_interval_stays_within_the_scene_means() -> None:
    # The scene with the extreme value sorts last: a resampling that never draws it caps the
    # interval at 10. Whatever the seed, 4/27 of the resamples have a mean <= 10/3 and 7/27 one
    # >= 70, far more than the 2.5% in each tail.
    for seed in range(5):
        (e,) = cluster_bootstrap(CONST, CONST_SCENES, n_boot=500, seed=seed)
        assert 0.0 <= e.lo <= e.mean <= e.hi <= 100.0
        assert e.lo <= 10.0 / 3.0 + 1e-9 and e.hi >= 70.0 - 1e-9


def test_interval_matches_an_explicit_loop_over_the_same_draws() -> None:
    rng = np.random.default_rng(4)
    sizes = [7, 30, 3, 12, 18]
    clusters = np.concatenate([np.full(n, f"scene{k}") for k, n in enumerate(sizes)])
    effect = np.array([0.0, 5.0, -3.0, 20.0, 1.0])
    v0 = np.concatenate([effect[k] + rng.normal(0, 1, n) for k, n in enumerate(sizes)])
    v1 = np.concatenate([rng.exponential(1 + k, n) for k, n in enumerate(sizes)])
    v1[:7] = np.nan          # the whole first scene unknown for the second metric
    v1[20] = np.nan
    vals = np.stack([v0, v1], axis=1)
    for level in (0.95, 0.8):
        ests = cluster_bootstrap(vals, clusters, n_boot=400, seed=11, level=level)
        for m, e in enumerate(ests):
            lo, hi = _explicit(vals[:, m], clusters, 400, 11, level)
            assert e.lo == pytest.approx(lo, rel=1e-10, abs=1e-12) and e.hi == pytest.approx(hi, rel=1e-10, abs=1e-12)
            col = vals[:, m]
            assert e.mean == pytest.approx(np.nanmean(col)) and e.n_windows == int(np.isfinite(col).sum())
        assert ests[0].n_scenes == 5 and ests[1].n_scenes == 4


def test_score_intervals_over_three_test_scenes(tmp_path: Path) -> None:
    """The scoring path: 3 test scenes whose predictions are off by 0, 5 and 50 px in x."""
    from hand_data import Agent, write_hand_dataset
    from oostraj_bench.evaluation.protocol import Prediction, validate_prediction
    from oostraj_bench.evaluation.scoring import score
    from oostraj_bench.data.storage import read_dataset
    from oostraj_bench.data.samples import WindowSpec
    from oostraj_bench.data.windows import build_windows

    scene = {"ctx:0": Agent((300.0, 400.0), visible=True), "ctx:1": Agent((600.0, 400.0), visible=True),
             "tgt": Agent((640.0, 360.0))}
    ids = ["s0000", "s0001", "s0002", "s0003"]
    ds = read_dataset(write_hand_dataset(tmp_path / "d", {s: scene for s in ids},
                                         {"train": ids[:1], "test": ids[1:]}, n_frames=40))
    w = build_windows(ds, "test", WindowSpec(t_obs=10, t_pred=10, stride=10, max_context=2, min_context=2), seed=0)
    assert len(w) == 9 and sorted(set(w.truth.scene_id)) == ids[1:]
    off = np.select([w.truth.scene_id == "s0001", w.truth.scene_id == "s0002"], [0.0, 5.0], 50.0)
    den, fut = w.truth.box_obs.astype(np.float64).copy(), w.truth.box_future.astype(np.float64).copy()
    den[..., 0] += off[:, None]
    fut[..., 0] += off[:, None]
    pred = validate_prediction(Prediction(den, fut), w.inputs, "t")
    out = score(pred, w.inputs, w.truth, n_boot=1000, seed=0)
    assert out.n_scenes == 3 and out.n_windows == 9
    m = out.metrics
    # one of the 4 box values off by d on every frame: MSE-D = MSE-P = d**2 / 4 / 2048, SUM twice that
    per_scene_sum = np.array([0.0, 5.0, 50.0]) ** 2 / 4 / 2048 * 2
    assert m["sum"].mean == pytest.approx(per_scene_sum.mean())
    assert m["sum"].lo == pytest.approx(0.0, abs=1e-12) and m["sum"].hi == pytest.approx(per_scene_sum[2])
    assert m["ade_p"].mean == pytest.approx(55.0 / 3) and m["ade_p"].hi == pytest.approx(50.0)
    assert m["ade_p"].lo == pytest.approx(0.0, abs=1e-12) and m["sum"].n_scenes == 3
    assert m["mse_d"].mean == pytest.approx(per_scene_sum.mean() / 2)
    # and the same numbers by the explicit loop over scenes
    sums = per_scene_sum[np.searchsorted(ids[1:], w.truth.scene_id.astype(str))]
    lo, hi = _explicit(sums, w.truth.scene_id, 1000, 0, 0.95)
    assert m["sum"].lo == pytest.approx(lo, abs=1e-12) and m["sum"].hi == pytest.approx(hi)


def test_the_run_seed_never_moves_the_intervals_and_old_records_say_theirs(tmp_path: Path) -> None:
    """Issue 14: ``--seeds 0,1,2`` changes the training, not the bootstrap (a fixed seed per task
    unless asked); a record written before keeps its run seed as its bootstrap seed."""
    import json

    from hand_data import Agent, write_hand_dataset
    from oostraj_bench.data.storage import read_dataset
    from oostraj_bench.data.samples import WindowSpec
    from oostraj_bench.data.windows import build_windows
    from oostraj_bench.evaluation.harness import DEFAULT_BOOTSTRAP_SEED, evaluate
    from oostraj_bench.evaluation.task_data import TaskData
    from oostraj_bench.evaluation.results import read_record, write_record

    ids = [f"s{k:04d}" for k in range(6)]  # 5 test scenes whose targets sit at different places
    scenes = {s: {"ctx:0": Agent((300.0, 400.0), visible=True), "ctx:1": Agent((600.0, 400.0), visible=True),
                  "tgt": Agent((200.0 + 150.0 * k, 360.0))} for k, s in enumerate(ids)}
    ds = read_dataset(write_hand_dataset(tmp_path / "d", scenes, {"train": ids[:1], "test": ids[1:]}, n_frames=40))
    spec = WindowSpec(t_obs=10, t_pred=10, stride=10, max_context=2, min_context=2)
    task = TaskData("hand-made", ds, *(build_windows(ds, s, spec, seed=0) for s in ("train", "val", "test")))
    model = "baselines.constant:MeanBox"  # deterministic: the same prediction for every seed
    a, b = (evaluate(task, model, n_boot=50, seed=s) for s in (0, 3))
    c = evaluate(task, model, n_boot=50, seed=0, bootstrap_seed=11)
    assert a.extra["bootstrap_seed"] == b.extra["bootstrap_seed"] == DEFAULT_BOOTSTRAP_SEED and c.bootstrap_seed == 11
    assert a.score.metrics == b.score.metrics, "the run seed moved the intervals"
    ma, mc = a.score.metrics["sum"], c.score.metrics["sum"]
    assert ma.mean == mc.mean and (ma.lo, ma.hi) != (mc.lo, mc.hi), "the bootstrap seed is not used"
    # a record from before issue 14 has no bootstrap_seed: its intervals came from its run seed
    path = write_record(tmp_path, b)
    raw = json.loads(path.read_text())
    del raw["extra"]["bootstrap_seed"]
    path.write_text(json.dumps(raw))
    assert read_record(path).bootstrap_seed == 3


def test_the_two_level_interval_covers_the_seeds_and_the_scenes() -> None:
    from oostraj_bench.evaluation.bootstrap import two_level_bootstrap

    counts = np.full(20, 10.0)
    scene = np.random.default_rng(0).uniform(1.0, 3.0, 20)
    same = np.tile(scene * 10.0, (3, 1))                         # three seeds that agree
    apart = same * np.array([[0.5], [1.0], [1.5]])              # three that do not
    one = two_level_bootstrap(same, counts, n_boot=2000)
    two = two_level_bootstrap(apart, counts, n_boot=2000)
    assert one.mean == pytest.approx(scene.mean()) == pytest.approx(two.mean)
    assert one.lo < one.mean < one.hi                              # the scenes' spread alone
    assert two.hi - two.lo > 2 * (one.hi - one.lo)                # plus the seeds'
    flat = two_level_bootstrap(np.full((3, 20), 20.0), counts)
    assert flat.lo == flat.hi == flat.mean == 2.0                  # nothing varies: no width
    with pytest.raises(ValueError, match="expected sums"):
        two_level_bootstrap(np.ones(20), counts)
