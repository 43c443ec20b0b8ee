"""The learned baselines: the networks attend over time (not across the batch), train, are
deterministic, round-trip through checkpoints, and refuse what they cannot use."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import torch

from oostraj_bench.baselines.learned import OOSTraj, TwoStage, Vanilla, ViTag
from oostraj_bench.baselines.vpd import project
from conftest import synthetic_dataset
from oostraj_bench.infra.errors import ConfigError, ModelError
from oostraj_bench.evaluation.protocol import validate_prediction
from oostraj_bench.data.storage import read_dataset
from oostraj_bench.data.samples import WindowSpec
from oostraj_bench.data.windows import build_windows

SPEC = WindowSpec(t_obs=20, t_pred=10, stride=5, max_context=4, min_context=2)
SMALL = dict(d_model=16, layers=1, heads=2, ff=32, token_stride=5, epochs=3, batch_size=16, progress=False)


@pytest.fixture(scope="module")
def windows(tmp_path_factory: pytest.TempPathFactory):
    ds = read_dataset(synthetic_dataset(tmp_path_factory.mktemp("learned") / "d", n_scenes=3, n_frames=60, noise_m=0.5))
    return build_windows(ds, "train", SPEC, 0), build_windows(ds, "test", SPEC, 0)


MODELS = [
    (Vanilla, {"backbone": "lstm"}), (Vanilla, {"backbone": "gru"}), (Vanilla, {"backbone": "rnn"}),
    (Vanilla, {"backbone": "transformer"}), (TwoStage, {"backbone": "gru"}), (ViTag, {}),
    (OOSTraj, {}), (OOSTraj, {"vpp": "projective"}), (OOSTraj, {"opd": "lstm"}),
    (OOSTraj, {"use_cpe": False}), (OOSTraj, {"use_mde": False}), (OOSTraj, {"use_vpp": False}),
    (OOSTraj, {"use_opd": False}), (OOSTraj, {"use_opd": False, "use_vpp": False}),
]


@pytest.mark.parametrize("cls,cfg", MODELS, ids=[f"{c.__name__}-{'-'.join(map(str, k.values())) or 'default'}" for c, k in MODELS])
def test_fit_predict_and_batch_independence(windows, cls, cfg) -> None:
    train, test = windows
    model = cls(**cfg, **SMALL)
    t0 = time.perf_counter()
    model.fit(train)
    fit_s = time.perf_counter() - t0
    pred = validate_prediction(model.predict(test.inputs), test.inputs, cls.__name__)
    assert pred.denoised_box.shape == test.truth.box_obs.shape and pred.future_box.shape == test.truth.box_future.shape
    # Attention and recurrence run over time within a window: one window alone gets the same
    # prediction as inside the whole batch (the released code's Transformers mixed the batch).
    one = model.predict(test.subset(np.array([1])).inputs)
    np.testing.assert_allclose(one.future_box[0], pred.future_box[1], rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(one.denoised_box[0], pred.denoised_box[1], rtol=1e-4, atol=1e-3)
    # 3 epochs over every training window, within the time the fit took seen from outside
    assert len(model.log.train_loss) == 3 and 0 < model.log.seconds <= fit_s
    assert model.log.windows_per_s == pytest.approx(3 * len(train) / model.log.seconds, rel=1e-9)


def test_training_reduces_the_loss_and_beats_the_untrained_net(windows) -> None:
    train, test = windows
    # one training scene, one camera: no rotation augmentation, which would need many scenes
    model = OOSTraj(vpp="projective", augment=False, **{**SMALL, "epochs": 12, "d_model": 32, "heads": 4})
    model.fit(train)
    log = model.log
    assert log.train_loss[-1] < 0.5 * log.train_loss[0], log.train_loss
    fresh = OOSTraj(vpp="projective", **{**SMALL, "epochs": 1, "d_model": 32, "heads": 4, "lr": 1e-9})
    fresh.fit(train)
    err = lambda m: np.mean((m.predict(test.inputs).denoised_box - test.truth.box_obs) ** 2)  # noqa: E731
    assert err(model) < 0.5 * err(fresh)


def test_rotation_augmentation_turns_the_world_only(windows) -> None:
    from oostraj_bench.baselines.tensors import fit_normaliser, make_batch
    from oostraj_bench.baselines.training import rotate_world

    train, _ = windows
    b = make_batch(train.inputs, fit_normaliser(train.inputs), train.truth)
    b.ctx_sensor[:, -1] = 0.0
    r = rotate_world(b, torch.Generator().manual_seed(0))
    torch.testing.assert_close(r.target.norm(dim=-1), b.target.norm(dim=-1))
    torch.testing.assert_close(r.ctx_sensor.norm(dim=-1), b.ctx_sensor.norm(dim=-1))
    assert not torch.allclose(r.target, b.target)
    assert torch.equal(r.ctx_box, b.ctx_box) and torch.equal(r.box_obs, b.box_obs) and (r.ctx_sensor[:, -1] == 0).all()
    # one rotation per window, shared by the target and its context
    v0 = torch.cat([b.target[:, 0], b.ctx_sensor[:, 0, 0]], -1)
    v1 = torch.cat([r.target[:, 0], r.ctx_sensor[:, 0, 0]], -1)
    dot = lambda v: (v[:, :2] * v[:, 2:]).sum(-1)  # noqa: E731
    torch.testing.assert_close(dot(v0), dot(v1))


def test_same_seed_same_predictions_other_seed_differs(windows) -> None:
    train, test = windows
    a, b, c = (OOSTraj(seed=s, **SMALL) for s in (3, 3, 4))
    for m in (a, b, c):
        m.fit(train)
    pa, pb, pc = (m.predict(test.inputs).future_box for m in (a, b, c))
    np.testing.assert_array_equal(pa, pb)
    assert not np.array_equal(pa, pc)


@pytest.mark.parametrize("cls", [Vanilla, TwoStage, ViTag, OOSTraj])
def test_the_harness_seed_reaches_every_learned_model(cls) -> None:
    from oostraj_bench.evaluation.protocol import instantiate

    assert instantiate(cls, {}, 5, cls.__name__).seed == 5
    assert instantiate(cls, {"seed": 2}, 5, cls.__name__).seed == 2


def test_checkpoint_round_trip_and_refusals(windows, tmp_path: Path) -> None:
    train, test = windows
    m = OOSTraj(**SMALL)
    m.fit(train)
    m.save(tmp_path / "ck")
    state = torch.load(tmp_path / "ck" / "weights.pt", weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())
    again = OOSTraj(**SMALL)
    again.load(tmp_path / "ck")
    np.testing.assert_array_equal(again.predict(test.inputs).future_box, m.predict(test.inputs).future_box)
    with pytest.raises(ModelError, match="checkpoint of model 'OOSTraj', not 'Vanilla'"):
        Vanilla(**SMALL).load(tmp_path / "ck")
    with pytest.raises(ModelError, match="settings"):
        OOSTraj(**{**SMALL, "d_model": 32}).load(tmp_path / "ck")
    (tmp_path / "ck" / "weights.pt").write_bytes(b"not a torch file")
    with pytest.raises(ModelError, match="unreadable checkpoint"):
        OOSTraj(**SMALL).load(tmp_path / "ck")
    with pytest.raises(ModelError, match="model.json missing"):
        OOSTraj(**SMALL).load(tmp_path)


def test_windows_without_context_are_refused(windows) -> None:
    train, _ = windows
    bare = train.subset(np.arange(len(train)))
    bare.inputs.context_mask = np.zeros_like(bare.inputs.context_mask)
    with pytest.raises(ModelError, match="no context agents"):
        OOSTraj(**SMALL).fit(bare)
    OOSTraj(use_cpe=False, **SMALL).fit(bare)  # the ablation without CPE does not need context


def test_bad_settings_are_type_errors() -> None:
    with pytest.raises(ConfigError, match="backbone"):
        Vanilla(backbone="mamba")
    with pytest.raises(ConfigError, match="vpp"):
        OOSTraj(vpp="cubic")
    with pytest.raises(TypeError, match="unexpected keyword"):
        OOSTraj(colour="red")


def test_projective_vpp_is_a_homography_with_size_over_depth() -> None:
    H = torch.tensor([[2.0, 0.0, 1.0], [0.0, 3.0, 0.0], [0.0, 0.5, 1.0]])
    params = torch.cat([H.flatten(), torch.tensor([0.4, 0.8])])[None, None].expand(1, 2, -1)
    xy = torch.tensor([[[1.0, 2.0], [0.0, 6.0]]])
    box = project("projective", params, xy, torch.zeros(1, 1))
    for k, (x, y) in enumerate(xy[0].tolist()):
        u, v, d = (H @ torch.tensor([x, y, 1.0])).tolist()
        d_eff = float(torch.nn.functional.softplus(torch.tensor(d), beta=4.0)) + 1e-2
        foot = [4 * np.tanh(u / d_eff / 4), 4 * np.tanh(v / d_eff / 4)]  # bounded to the extended plane
        w, h = 2 * np.tanh(0.4 / d_eff / 2), 2 * np.tanh(0.8 / d_eff / 2)
        np.testing.assert_allclose(box[0, k].tolist(), [foot[0] - w / 2, foot[1] - h, w, h], rtol=1e-5)
    A = torch.arange(12.0).view(4, 3) / 40.0
    lin = project("linear", A.flatten()[None, None], xy[:, :1], torch.zeros(1, 1))
    box = (A @ torch.tensor([1.0, 2.0, 1.0])).numpy()
    foot = 4 * np.tanh(np.array([box[0] + box[2] / 2, box[1] + box[3]]) / 4)
    size = 2 * np.tanh(box[2:] / 2)
    np.testing.assert_allclose(lin[0, 0].numpy(), [foot[0] - size[0] / 2, foot[1] - size[1], *size], rtol=1e-5)


@pytest.mark.parametrize("cfg", [{"vpp": "linear"}, {"vpp": "projective"}, {"use_vpp": False}])
def test_cpe_pools_only_the_context_slots_that_hold_an_agent(cfg) -> None:
    from oostraj_bench.baselines.nets import Shape, Width
    from oostraj_bench.baselines.tensors import Batch
    from oostraj_bench.baselines.vpd import OOSTrajNet

    shape = Shape(t_obs=20, t_pred=10, n_ctx=4, token_stride=5)
    torch.manual_seed(0)
    net = OOSTrajNet(shape, Width(16, 1, 2, 32, 0.0), **cfg)
    with torch.no_grad():  # the output layers start at zero: give the CPE a say in the output
        for layer in (net.cpe_out, net.mde_out):
            torch.nn.init.normal_(layer.weight, std=0.3)
            torch.nn.init.normal_(layer.bias, std=0.3)
    net.eval()
    B, N = 3, 4
    mask = torch.tensor([[True, True, False, False], [True, True, True, False], [True, True, True, True]])
    g = torch.Generator().manual_seed(1)
    target, cs0, cb0 = torch.randn(B, 20, 2, generator=g), torch.randn(B, N, 20, 2, generator=g), \
        0.3 * torch.randn(B, N, 20, 4, generator=g)

    def batch(garbage_scale: float, seed: int) -> Batch:
        """The same agents, with the empty (masked) slots filled with seeded garbage."""
        gg = torch.Generator().manual_seed(seed)
        empty = ~mask[:, :, None, None]
        cs = torch.where(empty, garbage_scale * torch.randn(B, N, 20, 2, generator=gg), cs0)
        cb = torch.where(empty, garbage_scale * torch.randn(B, N, 20, 4, generator=gg), cb0)
        return Batch(target.clone(), torch.zeros(B, dtype=torch.long), cs, cb, mask.clone())

    with torch.no_grad():
        ref = net(batch(0.0, 0))
        for scale, seed in ((5.0, 1), (50.0, 2)):
            out = net(batch(scale, seed))
            for a, b in zip(out, ref):
                torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)
        # window 0 holds 2 agents: the same output as a batch with only those 2 slots
        b0 = batch(3.0, 3).take(torch.tensor([0]))
        two = Batch(b0.target, b0.target_type, b0.ctx_sensor[:, :2], b0.ctx_box[:, :2], b0.ctx_mask[:, :2])
        for a, b in zip(net(two), ref):
            torch.testing.assert_close(a, b[:1], rtol=1e-5, atol=1e-5)
        # while an agent that is there does change it
        moved = batch(0.0, 0)
        moved.ctx_box[0, 1] += 0.5
        assert not torch.allclose(net(moved)[0][0], ref[0][0], atol=1e-4)


def test_asking_for_cuda_where_there_is_none_is_one_config_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ConfigError, match="device: 'cuda' was asked for, but torch sees no CUDA device"):
        OOSTraj(device="cuda", **{k: v for k, v in SMALL.items() if k != "device"})
    OOSTraj(device="auto", **SMALL)   # auto falls back to the CPU


def test_a_global_origin_keeps_where_the_agents_are(windows, tmp_path: Path) -> None:
    """``origin = "global"`` (the paper's inputs, for the fixed-camera task): one origin fitted on
    the training split, so two windows whose agents stand apart see different offsets; the
    default per-window origin removes that. The origin travels with the checkpoint, and a
    checkpoint of the one is refused by a config of the other."""
    from oostraj_bench.baselines.tensors import Normaliser, fit_normaliser, make_batch, window_origin

    train, test = windows
    g = fit_normaliser(train.inputs, "global")
    w = fit_normaliser(train.inputs)
    assert w.origin is None and g.origin is not None
    np.testing.assert_allclose(g.origin, train.inputs.target_sensor.astype(np.float64).reshape(-1, 2).mean(0), rtol=1e-9)
    np.testing.assert_allclose(g.origins(test.inputs), np.broadcast_to(g.origin, (len(test), 2)))
    np.testing.assert_allclose(w.origins(test.inputs), window_origin(test.inputs))
    bg, bw = make_batch(test.inputs, g), make_batch(test.inputs, w)
    want = (test.inputs.target_sensor - np.asarray(g.origin)) / g.sensor_scale
    np.testing.assert_allclose(bg.target.numpy(), want, rtol=1e-5, atol=1e-5)
    # per window, the offsets' means differ by the window origin: the agents' place is kept only globally
    shift = (bg.target.mean(1) * g.sensor_scale - bw.target.mean(1) * w.sensor_scale).numpy()
    np.testing.assert_allclose(shift, window_origin(test.inputs) - np.asarray(g.origin), atol=1e-3)
    assert Normaliser.from_json(g.to_json()) == g and "origin" not in w.to_json()
    m = Vanilla(backbone="gru", origin="global", augment=False, **SMALL)
    m.fit(train)
    m.save(tmp_path / "ck")
    again = Vanilla(backbone="gru", origin="global", augment=False, **SMALL)
    again.load(tmp_path / "ck")
    np.testing.assert_array_equal(again.predict(test.inputs).future_box, m.predict(test.inputs).future_box)
    with pytest.raises(ModelError, match="settings"):
        Vanilla(backbone="gru", **SMALL).load(tmp_path / "ck")
    with pytest.raises(ConfigError, match="origin: expected one of"):
        Vanilla(origin="scene")
