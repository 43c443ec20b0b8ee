"""README's figures, drawn from the published records alone (``leaderboard/results``).

Run:  .venv/bin/python docs/figures.py [--results leaderboard/results] [--out docs]

``rig_pose.png``: RigPose on the static-camera v2 tasks beside the true-camera reference, the
geometric CalibratedPinhole, the paper's OOSTraj (mean over its seeds) and the better floor (left,
test SUM on a log axis); and where RigPose's SUM lies against the reference's, by why the target
is out of sight (right, static-v2).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from oostraj_bench.board.rows import Row, group_rows
from oostraj_bench.evaluation.results import read_records
from oostraj_bench.infra.atomic import save_figure_atomic

TASKS = ("synth-urban-static-v2", "synth-urban-static-calib-v2", "synth-urban-masked-v2", "synth-urban-static-fixed-v2")
#: (label, how a row is picked, colour)
SERIES = (("true-camera reference", lambda r: r.reference, "black"),
          ("RigPose (this project)", lambda r: r.name == "RigPose", "tab:blue"),
          ("CalibratedPinhole", lambda r: r.name == "CalibratedPinhole", "tab:orange"),
          ("OOSTraj (the paper's)", lambda r: r.name == "OOSTraj", "tab:red"),
          ("better floor", lambda r: r.floor, "0.6"))


def _pick(rows: list[Row], which) -> Row | None:
    """The first row (rows are sorted by SUM) that ``which`` picks."""
    return next((r for r in rows if which(r)), None)


def rig_pose_figure(results: Path, out: Path) -> Path:
    """Draw ``rig_pose.png`` into ``out`` from the records in ``results``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    records, _ = read_records(results)
    boards = {b.task: b for b in group_rows(records) if not b.several}
    tasks = [t for t in TASKS if t in boards]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.2), dpi=110, gridspec_kw={"width_ratios": [3, 2]})
    width = 0.8 / len(SERIES)
    for k, (label, which, colour) in enumerate(SERIES):
        vals = []
        for t in tasks:
            row = _pick(boards[t].rows, which)
            vals.append(row.value("sum")[0] if row is not None else np.nan)
        x = np.arange(len(tasks)) + (k - (len(SERIES) - 1) / 2) * width
        ax.bar(x, vals, width, label=label, color=colour)
        for xi, v in zip(x, vals):
            if np.isfinite(v):
                ax.text(xi, v * 1.08, f"{v:.3g}", ha="center", va="bottom", fontsize=7, rotation=90)
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(tasks)), [t.removeprefix("synth-urban-").removesuffix("-v2") for t in tasks])
    ax.set_ylabel("test SUM (log scale; lower is better)")
    ax.set_title("static-camera v2 tasks")
    ax.set_ylim(top=ax.get_ylim()[1] * 3)
    ax.legend(fontsize=8, loc="upper left", ncol=2, frameon=False)
    ax.grid(axis="y", alpha=0.3, which="both")
    rows = boards["synth-urban-static-v2"].rows if "synth-urban-static-v2" in boards else []
    ref, rig = _pick(rows, lambda r: r.reference), _pick(rows, lambda r: r.name == "RigPose")
    if ref is not None and rig is not None:
        reasons = sorted(rig.records[0].score.strata.get("reason", {}))
        for k, (row, colour, label) in enumerate(((ref, "black", "reference"), (rig, "tab:blue", "RigPose"))):
            st = row.records[0].score.strata["reason"]
            vals = [st[r]["sum"].mean if r in st else np.nan for r in reasons]
            bx.bar(np.arange(len(reasons)) + (k - 0.5) * 0.38, vals, 0.38, color=colour, label=label)
        n = [rig.records[0].score.strata["reason"][r]["sum"].n_windows for r in reasons]
        bx.set_xticks(np.arange(len(reasons)), [f"{r}\n({c} windows)" for r, c in zip(reasons, n)])
        bx.set_ylabel("test SUM")
        bx.set_title("static-v2, by why the target is out of sight")
        bx.legend(fontsize=8, frameon=False)
        bx.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return save_figure_atomic(fig, out / "rig_pose.png")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", default="leaderboard/results")
    p.add_argument("--out", default="docs")
    a = p.parse_args()
    print(f"wrote {rig_pose_figure(Path(a.results), Path(a.out))}")


if __name__ == "__main__":
    main()
