"""Training benchmarks of the OOSTraj model: the default config against the paper-size config.

``paper size`` is the released code's architecture (DESIGN.md): Transformer encoders of 8 layers,
width 256, 4 heads, feed-forward 1024, attending over all 100 frames (token stride 1).

1. ``throughput``: training windows per second of each config, on the same windows of the
   paper's shape (100 + 100 frames, 8 context slots), in the same run; the ratio (target >= 5).
2. ``equal budget`` (``make bench-paper``, about 2 x BUDGET minutes plus the data and 3 minutes
   of paper-size prediction): both configs trained on ``synth-urban-static-v1`` for the same
   wall-clock budget, then scored on the same 500 seeded test windows; the default should reach
   at least the paper-size test SUM.

3. ``RigPose`` (``--rig-pose DATASET_DIR``, a static-camera task such as synth-urban-static-v2):
   the fit (training windows per second, the rig, noise and motion read off the training split)
   and the prediction of the test split (windows per second) of this project's model, beside the
   default OOSTraj's training throughput of item 1 in the same run (targets on static-v2: fit
   under 10 minutes, prediction under 60 s). ``--model SPEC --config JSON`` times another of
   this project's models the same way, e.g. the board's ``WindowRigPose (shared GPS + rig
   check)``: ``--model baselines.rig_pose_window:WindowRigPose --config '{"pose_solver":
   "gls-shared", "rig_check": true}'`` (issue 27's targets on the static task: fit under 15
   minutes, prediction under 60 s).

Run: ``python benchmarks/training.py [--paper-budget MINUTES] [--rig-pose DATASET_DIR [--model SPEC] [--config JSON]]``.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

PAPER_SIZE = dict(d_model=256, layers=8, heads=4, ff=1024, token_stride=1)


def _batch(n: int, t_obs: int = 100, t_pred: int = 100, n_ctx: int = 8, seed: int = 0):
    from oostraj_bench.baselines.tensors import Batch

    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    return Batch(r(n, t_obs, 2), torch.zeros(n, dtype=torch.int64), r(n, n_ctx, t_obs, 2), 0.1 * r(n, n_ctx, t_obs, 4),
                 torch.ones(n, n_ctx, dtype=torch.bool), 0.1 * r(n, t_obs, 4), 0.1 * r(n, t_pred, 4))


def train_throughput(config: dict, batch_size: int, steps: int, t_obs: int = 100, t_pred: int = 100) -> float:
    """Training windows per second (forward, loss, backward, Adam step) of OOSTraj with ``config``."""
    from oostraj_bench.baselines.learned import OOSTraj
    from oostraj_bench.baselines.nets import Shape
    from oostraj_bench.baselines.training import frames, paper_loss

    model = OOSTraj(**config)
    net = model.build(Shape(t_obs, t_pred, 8, model.token_stride))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    b = _batch(batch_size, t_obs, t_pred)
    net.train()

    def step() -> None:
        den, fut = frames(net, b, t_obs, t_pred)
        loss = paper_loss(den, fut, b)
        opt.zero_grad()
        loss.backward()
        opt.step()

    step()  # warm-up
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    return batch_size * steps / (time.perf_counter() - t0)


def bench_throughput() -> dict[str, float]:
    """Default vs paper-size training throughput in the same run."""
    default = train_throughput({}, batch_size=64, steps=4)
    paper = train_throughput(PAPER_SIZE, batch_size=8, steps=2)
    n_default = _n_params({})
    n_paper = _n_params(PAPER_SIZE)
    return {"default_wps": default, "paper_wps": paper, "ratio": default / paper,
            "default_params": n_default, "paper_params": n_paper}


def _n_params(config: dict) -> int:
    from oostraj_bench.baselines.learned import OOSTraj
    from oostraj_bench.baselines.nets import Shape

    m = OOSTraj(**config)
    return sum(p.numel() for p in m.build(Shape(100, 100, 8, m.token_stride)).parameters())


def bench_equal_budget(minutes: float, n_test: int = 500) -> dict[str, float]:
    """Both configs trained on synth-urban-static-v1 for ``minutes`` each; the test SUM of each
    on the same seeded ``n_test`` test windows (the paper-size model predicts about 5 windows/s
    on 2 cores, so the 5,185 test windows would take it 20 minutes)."""
    import numpy as np

    from oostraj_bench.baselines.learned import OOSTraj
    from oostraj_bench.evaluation.task_data import load_task
    from oostraj_bench.evaluation.scoring import score

    task = load_task("synth-urban-static-v1", workers=2)
    idx = np.sort(np.random.default_rng(0).choice(len(task.test), min(n_test, len(task.test)), replace=False))
    test = task.test.subset(idx)
    out: dict[str, float] = {"n_test": float(len(test))}
    for key, cfg in (("default", {}), ("paper", {**PAPER_SIZE, "batch_size": 16})):
        m = OOSTraj(max_minutes=minutes, **cfg)
        t0 = time.perf_counter()
        m.fit(task.train, task.val)
        out[f"{key}_fit_s"] = time.perf_counter() - t0
        out[f"{key}_epochs"] = len(m.log.train_loss)
        out[f"{key}_wps"] = m.log.windows_per_s
        res = score(m.predict(test.inputs), test.inputs, test.truth, n_boot=200)
        out[f"{key}_sum"] = res.mean("sum")
    return out


def bench_rig_pose(path: str, spec: str = "baselines.rig_pose:RigPose", config: dict | None = None) -> dict[str, float]:
    """The fit and test prediction of the model ``spec`` (``module:Class``, RigPose by default)
    with ``config`` on the dataset at ``path``: seconds and windows per second."""
    from oostraj_bench.evaluation.protocol import load_model_class
    from oostraj_bench.evaluation.task_data import load_task

    task = load_task(None, data=path, progress=False)
    model = load_model_class(spec)(**(config or {}))
    t0 = time.perf_counter()
    model.fit(task.train, task.val)
    fit_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.predict(task.test.inputs)
    predict_s = time.perf_counter() - t0
    return {"task": task.task, "n_train": len(task.train), "n_test": len(task.test), "fit_s": fit_s,
            "predict_s": predict_s, "fit_wps": len(task.train) / fit_s, "predict_wps": len(task.test) / predict_s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paper-budget", type=float, help="also train both configs on synth-urban-static-v1 for this many minutes")
    ap.add_argument("--rig-pose", metavar="DATASET_DIR", help="also fit and run RigPose on this static-camera dataset")
    ap.add_argument("--model", default="baselines.rig_pose:RigPose", help="with --rig-pose: the model (module:Class)")
    ap.add_argument("--config", default="{}", help="with --rig-pose: the model's config, a JSON object")
    args = ap.parse_args()
    try:
        config = json.loads(args.config)
    except json.JSONDecodeError as exc:
        ap.error(f"--config: not JSON ({exc})")
    if not isinstance(config, dict):
        ap.error(f"--config: expected a JSON object, got {args.config!r}")
    t = bench_throughput()
    print(f"training    OOSTraj default {t['default_wps']:.0f} windows/s ({t['default_params'] / 1e6:.2f} M params), "
          f"paper size {t['paper_wps']:.1f} windows/s ({t['paper_params'] / 1e6:.1f} M params), "
          f"ratio = {t['ratio']:.1f}  (target >= 5)")
    if args.paper_budget:
        e = bench_equal_budget(args.paper_budget)
        print(f"training    equal budget of {args.paper_budget:g} min on synth-urban-static-v1: "
              f"{e['n_test']:.0f} test windows: default {e['default_epochs']:.0f} epochs, test SUM {e['default_sum']:.2f}; "
              f"paper size {e['paper_epochs']:.0f} epochs, test SUM {e['paper_sum']:.2f}  (target: default <= paper size)")
    if args.rig_pose:
        r = bench_rig_pose(args.rig_pose, args.model, config)
        name = args.model.rsplit(":", 1)[-1] + (f" {json.dumps(config, sort_keys=True)}" if config else "")
        target = "under 600 s" if args.model == "baselines.rig_pose:RigPose" else "under 900 s on the static task"
        print(f"training    {name} on {r['task']}: fit {r['fit_s']:.0f} s ({r['fit_wps']:.0f} training windows/s, "
              f"{r['fit_wps'] / t['default_wps']:.2f}x the default OOSTraj's training throughput above; target "
              f"{target}), test prediction {r['predict_s']:.1f} s ({r['predict_wps']:.0f} windows/s; target "
              f"under 60 s)")


if __name__ == "__main__":
    main()
