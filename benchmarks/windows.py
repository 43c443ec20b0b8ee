"""Benchmark: leak-free window cutting against the overlapping (v1) cutter on the same data.

Cuts the windows of a dataset's splits with its own window spec, ``leak_free = false`` (the cut
of the v1 tasks, unchanged) and ``leak_free = true`` (the v2 tasks' cut of val and test), best of
``--repeat`` runs each, and prints ``leak-free / overlapping`` time ratios: over val and test
(where the two differ) and over all three splits (what loading a task costs). Target: within
1.5x. Also printed, for information: the same with a calibration history.

Run: ``python benchmarks/windows.py [DATA_DIR] [--repeat 5] [--calib-s 10]``; without
``DATA_DIR`` it generates ``synth-urban-static-mini`` into a temporary directory (~15 s).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path


def _best(fn, repeat: int) -> tuple[float, int]:
    best, n = float("inf"), 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        n = fn()
        best = min(best, time.perf_counter() - t0)
    return best, n


def bench_cut(data: Path, repeat: int = 5, calib_s: float = 10.0) -> dict[str, float]:
    """Best-of-``repeat`` seconds to cut ``data``'s windows with each spec, and the ratios."""
    from oostraj_bench.data.storage import read_dataset
    from oostraj_bench.data.samples import window_spec
    from oostraj_bench.data.windows import build_windows

    ds = read_dataset(data)
    base = window_spec(ds.meta.config, "dataset.json: config.windows")
    seed = int(ds.meta.config.get("task", {}).get("seed", 0))
    specs = {"overlapping": dataclasses.replace(base, leak_free=False),
             "leak_free": dataclasses.replace(base, leak_free=True),
             "leak_free_calib": dataclasses.replace(base, leak_free=True, calib_history_s=calib_s)}
    build_windows(ds, "test", specs["leak_free"], seed)     # warm-up: imports, first Arrow filters
    out: dict[str, float] = {"dataset": ds.meta.name}
    for name, spec in specs.items():
        for group, splits in (("heldout", ("val", "test")), ("all", ("train", "val", "test"))):
            t, n = _best(lambda: sum(len(build_windows(ds, s, spec, seed)) for s in splits), repeat)
            out[f"{name}_{group}_s"], out[f"{name}_{group}_windows"] = t, n
    for group in ("heldout", "all"):
        out[f"ratio_{group}"] = out[f"leak_free_{group}_s"] / out[f"overlapping_{group}_s"]
        out[f"ratio_calib_{group}"] = out[f"leak_free_calib_{group}_s"] / out[f"overlapping_{group}_s"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="?", type=Path, help="a dataset directory (default: generate the mini task)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--calib-s", type=float, default=10.0, help="calibration history for the information line")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        data = args.data
        if data is None:
            from oostraj_bench.generators.pipeline import generate
            from oostraj_bench.data.tasks import read_task_config
            from oostraj_bench.evaluation.catalogue import default_registry

            data = Path(tmp) / "mini"
            generate(read_task_config(default_registry().get("synth-urban-static-mini")), data, workers=1,
                     progress=False)
        r = bench_cut(data, args.repeat, args.calib_s)
    print(f"windows of {r['dataset']} (best of {args.repeat}):")
    for group, what in (("heldout", "val + test"), ("all", "train + val + test")):
        print(f"  {what}: overlapping {r[f'overlapping_{group}_s']:.3f} s ({r[f'overlapping_{group}_windows']} windows), "
              f"leak-free {r[f'leak_free_{group}_s']:.3f} s ({r[f'leak_free_{group}_windows']} windows), "
              f"ratio {r[f'ratio_{group}']:.2f}x (target <= 1.5x)")
        print(f"    with a {args.calib_s:g} s calibration history: {r[f'leak_free_calib_{group}_s']:.3f} s "
              f"({r[f'leak_free_calib_{group}_windows']} windows), ratio {r[f'ratio_calib_{group}']:.2f}x (information)")


if __name__ == "__main__":
    main()
