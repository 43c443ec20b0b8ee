"""The true-camera reference: its motion model per agent type, chosen on the training split only."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from conftest import synthetic_dataset
from oostraj_bench.geometry.noise import GpsNoiseConfig
from oostraj_bench.geometry.camera import box_corners
from oostraj_bench.evaluation.reference import (
    ANY_TYPE,
    CANDIDATES,
    REFERENCE_NAME,
    Motion,
    choose_motion,
    choose_reference,
    context_offset,
    motions,
    process_noise,
    reference_predict,
)
from oostraj_bench.data.storage import read_dataset
from oostraj_bench.data.samples import WindowSet, WindowSpec
from oostraj_bench.data.windows import build_windows

SPEC = WindowSpec(t_obs=30, t_pred=30, stride=10, max_context=4, min_context=2)
#: The GPS the hand-made tracks are given: white noise on every frame (10 Hz fixes).
GPS = GpsNoiseConfig(sigma_white_m=0.5, sigma_bias_m=0.0, rate_hz=10.0)


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory):
    """The hand-built dataset (static camera) and its test windows, whose cameras the hand-made
    windows below borrow."""
    ds = read_dataset(synthetic_dataset(tmp_path_factory.mktemp("ref") / "synth", n_frames=80))
    return ds, build_windows(ds, "test", SPEC, seed=0)


def _project(xy: np.ndarray, heading: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Boxes (B, T, 4) of 0.3 x 0.5 x 1.75 m agents at (B, T, 2) m through cameras (B, T, 3, 4)."""
    c = box_corners(xy[..., 0], xy[..., 1], heading, 0.3, 0.5, 1.75)                 # (B, T, 8, 3)
    h = np.einsum("btij,btkj->btki", P[..., :3].astype(np.float64), c) + P[..., None, :, 3]
    u, v = h[..., 0] / h[..., 2], h[..., 1] / h[..., 2]
    return np.stack([u.min(-1), v.min(-1), u.max(-1) - u.min(-1), v.max(-1) - v.min(-1)], axis=-1)


def _hand_windows(base: WindowSet, motion: str, n: int = 40, seed: int = 0, noise_m: float = 0.0,
                  kind: str = "pedestrian") -> WindowSet:
    """``n`` windows of ``kind`` agents 12-22 m ahead of ``base``'s camera that stand ``still``,
    ``walk`` at a constant 1.3 m/s or ``slow`` down (velocity decaying with a 3 s time
    constant), with white sensor noise of ``noise_m`` m; true boxes through the true camera."""
    ws = base.subset(np.arange(n) % len(base))
    T, Tp, dt = ws.inputs.target_sensor.shape[1], ws.inputs.horizon, ws.inputs.dt
    t = np.arange(T + Tp) * dt
    rng = np.random.default_rng(seed)
    p0 = np.column_stack([rng.uniform(12, 22, n), rng.uniform(-4, 4, n)])
    angle = rng.uniform(0, 2 * np.pi, n)
    v = 1.3 * np.column_stack([np.cos(angle), np.sin(angle)])
    f = {"still": 0 * t, "walk": t, "slow": 3.0 * (1 - np.exp(-t / 3.0))}[motion]
    xy = p0[:, None, :] + v[:, None, :] * f[None, :, None]                        # (n, T + Tp, 2)
    box = _project(xy, np.broadcast_to(angle[:, None], xy.shape[:2]), ws.truth.camera_P)
    sensor = (xy[:, :T] + rng.normal(0, noise_m, (n, T, 2)) if noise_m else xy[:, :T]).astype(np.float32)
    inputs = replace(ws.inputs, target_sensor=sensor, target_sensor_nearest=sensor.copy(),
                     target_type=np.full(n, kind, dtype=object))
    truth = replace(ws.truth, box_obs=box[:, :T].astype(np.float32), box_future=box[:, T:].astype(np.float32),
                    world_obs=xy[:, :T].astype(np.float32), world_future=xy[:, T:].astype(np.float32))
    return WindowSet(inputs, truth)


def _choice(train: WindowSet):
    return choose_motion(train, GPS, process_noise(train, train.inputs.dt))


def test_motion_factors_by_hand() -> None:
    t = np.array([0.0, 1.0, 3.0])
    np.testing.assert_array_equal(Motion("position").factor(t), [0, 0, 0])
    np.testing.assert_array_equal(Motion("velocity").factor(t), t)
    np.testing.assert_allclose(Motion("damped", 2.0).factor(t), [0, 2 * (1 - np.exp(-0.5)), 2 * (1 - np.exp(-1.5))])
    with pytest.raises(ValueError, match="tau_s"):
        Motion("damped")
    with pytest.raises(ValueError, match="tau_s"):
        Motion("velocity", 3.0)
    with pytest.raises(ValueError, match="motion model"):
        Motion("teleport")
    assert CANDIDATES[0] == Motion("position") and Motion("velocity") in CANDIDATES


def test_agents_standing_still_get_constant_position(synth) -> None:
    _, base = synth
    choice = _choice(_hand_windows(base, "still", noise_m=0.5))
    assert choice["pedestrian"].motion == Motion("position")
    sums = choice["pedestrian"].sums
    assert sums["position"] < min(v for k, v in sums.items() if k != "position"), "a clear choice, not a tie"


def test_agents_walking_straight_get_constant_velocity(synth) -> None:
    _, base = synth
    choice = _choice(_hand_windows(base, "walk"))
    assert choice["pedestrian"].motion == Motion("velocity")
    assert choice["pedestrian"].sums["velocity"] < 0.5 * choice["pedestrian"].sums["damped:32"]


def test_agents_slowing_down_get_damped_velocity(synth) -> None:
    _, base = synth
    c = _choice(_hand_windows(base, "slow"))["pedestrian"]
    assert c.motion.model == "damped" and 0.25 <= c.motion.tau_s <= 4.0
    assert c.train_sum < min(c.sums["position"], c.sums["velocity"])


def test_each_type_gets_its_own_model_and_unseen_types_the_overall_one(synth) -> None:
    _, base = synth
    still = _hand_windows(base, "still", n=30, noise_m=1.0, kind="vehicle")
    walk = _hand_windows(base, "walk", n=10, seed=1)
    both = WindowSet(*(type(a)(**{f: _cat(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__})
                       for a, b in ((still.inputs, walk.inputs), (still.truth, walk.truth))))
    choice = _choice(both)
    assert choice["vehicle"].motion == Motion("position") and choice["pedestrian"].motion == Motion("velocity")
    assert choice["vehicle"].n_windows == 30 and choice[ANY_TYPE].n_windows == 40
    # A cyclist (unseen in training) follows the choice over all training windows: here neither
    # type's model, and not today's constant velocity.
    assert choice[ANY_TYPE].motion.model == "damped"
    test = replace(walk.inputs, target_type=np.full(len(walk), "cyclist", dtype=object))
    q = process_noise(both, both.inputs.dt)
    pred = reference_predict(test, walk.truth, GPS, q, motions(choice))
    by_hand = reference_predict(test, walk.truth, GPS, q, {"cyclist": choice[ANY_TYPE].motion})
    np.testing.assert_array_equal(pred.future_box, by_hand.future_box)


def _cat(a, b):
    return np.concatenate([a, b]) if isinstance(a, np.ndarray) and a.ndim >= 1 else a


def test_the_choice_is_made_from_train_and_val_only(synth) -> None:
    from oostraj_bench.evaluation.harness import evaluate_reference
    from oostraj_bench.evaluation.task_data import TaskData

    ds, base = synth
    train = _hand_windows(base, "still", noise_m=0.5)
    test = _hand_windows(base, "walk", n=12, seed=5)
    rec = evaluate_reference(TaskData("synthetic-test", ds, train, train, test), n_boot=10)
    assert rec.reference and rec.name == REFERENCE_NAME and "not a bound" in rec.name
    assert rec.config["motion"]["pedestrian"]["model"] == "position"
    json.dumps(rec.config, allow_nan=False)   # the choice, its constants and the candidates' sums: JSON
    # Other test truth (standing still, as in training; then slowing down): the same choice and constants.
    for other in (_hand_windows(base, "still", n=12, seed=5, noise_m=0.5), _hand_windows(base, "slow", n=12, seed=6)):
        again = evaluate_reference(TaskData("synthetic-test", ds, train, train, replace(test, truth=other.truth)), n_boot=10)
        assert again.config == rec.config
        assert again.score.metrics["sum"].mean != rec.score.metrics["sum"].mean
    # And the training and val truth do decide it (the process noise from train, the choice on val).
    walk = _hand_windows(base, "walk")
    moved = evaluate_reference(TaskData("synthetic-test", ds, walk, walk, test), n_boot=10)
    assert moved.config["motion"]["pedestrian"]["model"] == "velocity"
    assert moved.config["motion"]["pedestrian"]["chosen_on"] == "val"
    assert moved.score.metrics["sum"].mean < 0.2 * rec.score.metrics["sum"].mean


def test_the_motion_model_moves_the_future(synth) -> None:
    _, base = synth
    w = _hand_windows(base, "walk", n=8)
    q = process_noise(w, w.inputs.dt)
    # Without a choice: constant velocity, the reference before issue 11; exact up to the box
    # model on noise-free straight lines.
    default = reference_predict(w.inputs, w.truth, GPS, q)
    cv = reference_predict(w.inputs, w.truth, GPS, q, {ANY_TYPE: Motion("velocity")})
    np.testing.assert_array_equal(default.future_box, cv.future_box)
    assert np.abs(default.future_box - w.truth.box_future).max() < 3.0
    # Constant position: the static camera sees the same box on every future frame.
    still = reference_predict(w.inputs, w.truth, GPS, q, {"pedestrian": Motion("position")})
    np.testing.assert_allclose(still.future_box, np.repeat(still.future_box[:, :1], w.inputs.horizon, axis=1),
                               atol=1e-9)
    np.testing.assert_array_equal(still.denoised_box, default.denoised_box)
    # Damped: between the two, and closer to standing still for a short time constant.
    short, long_ = (reference_predict(w.inputs, w.truth, GPS, q, {"pedestrian": Motion("damped", tau)}).future_box
                    for tau in (0.25, 32.0))
    gap = lambda a, b: np.abs(a[:, -1] - b[:, -1]).mean()   # noqa: E731
    assert gap(short, still.future_box) < gap(long_, still.future_box) < gap(default.future_box, still.future_box)


def _shared_error_windows(base: WindowSet, n: int = 40, shared_m: float = 3.0, seed: int = 5) -> tuple[WindowSet, np.ndarray]:
    """Walking targets with 4 context agents standing 8-20 m ahead of the camera; every receiver
    of a window (target and context) off by the same seeded ``shared_m`` m offset, plus 0.3 m of
    white noise each; boxes through the true cameras. Returns the windows and the offsets (n, 2)."""
    ws = _hand_windows(base, "walk", n=n, seed=seed)
    T = ws.inputs.target_sensor.shape[1]
    rng = np.random.default_rng(seed + 1)
    ang = rng.uniform(0, 2 * np.pi, n)
    offset = shared_m * np.column_stack([np.cos(ang), np.sin(ang)])
    N = 4
    pos = np.stack([rng.uniform(8, 20, (n, N)), rng.uniform(-5, 5, (n, N))], -1)      # (n, N, 2)
    xy = np.broadcast_to(pos[:, :, None], (n, N, T, 2))
    heading = rng.uniform(-np.pi, np.pi, (n, N, 1)) * np.ones((1, 1, T))
    P = ws.truth.camera_P[:, :T]
    box = np.stack([_project(xy[:, a], heading[:, a], P) for a in range(N)], axis=1)  # (n, N, T, 4)
    ctx = xy + offset[:, None, None] + rng.normal(0, 0.3, (n, N, T, 2))
    tgt = ws.truth.world_obs + offset[:, None] + rng.normal(0, 0.3, (n, T, 2))
    inputs = replace(ws.inputs, target_sensor=tgt.astype(np.float32), target_sensor_nearest=tgt.astype(np.float32),
                     context_sensor=ctx.astype(np.float32), context_box=box.astype(np.float32),
                     context_mask=np.ones((n, N), bool), context_type=np.full((n, N), "pedestrian", object))
    return WindowSet(inputs, ws.truth), offset


def test_the_context_through_the_true_camera_gives_the_shared_gps_error(synth) -> None:
    """The differential member: context agents' GPS less where their boxes say they stand, through
    the true camera, is the error they share with the target (planted: without the foot reach,
    or with the axes of the offset swapped, the estimate is off by more than the tolerance)."""
    _, base = synth
    ws, offset = _shared_error_windows(base)
    T = ws.inputs.target_sensor.shape[1]
    est = context_offset(ws.inputs, ws.truth.camera_P[:, :T])
    assert np.nanmax(np.linalg.norm(est - offset, axis=1)) < 0.35
    none = replace(ws.inputs, context_mask=np.zeros_like(ws.inputs.context_mask))
    assert np.isnan(context_offset(none, ws.truth.camera_P[:, :T])).all()
    gps = GpsNoiseConfig(sigma_white_m=0.3, sigma_bias_m=0.0, shared_sigma_m=3.0, rate_hz=10.0)
    q = process_noise(ws, ws.inputs.dt)
    plain = reference_predict(ws.inputs, ws.truth, gps, q)
    corrected = reference_predict(ws.inputs, ws.truth, gps, q, differential=frozenset({"pedestrian"}))
    err = lambda p: float(np.mean(np.abs(p.denoised_world - ws.truth.world_obs)))
    assert err(corrected) < 0.3 * err(plain)
    chosen = choose_reference(ws, ws, gps, q)
    assert chosen["pedestrian"].differential and chosen["pedestrian"].as_dict()["differential"] is True
    # without a shared error in the task's noise the family has no differential member
    assert not choose_reference(ws, ws, replace(gps, shared_sigma_m=0.0), q)["pedestrian"].differential
