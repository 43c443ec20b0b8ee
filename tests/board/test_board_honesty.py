"""What the board's tables claim agrees with what the records hold (issue 26): a per-row table
uses the seeds of the headline, the overview is keyed by the rows' identity and ranks only rows
scored on every task, the marks say what the bootstrap shows."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.board.rows import BOARD_STRATA, group_rows, stratum_sum, strata_table
from oostraj_bench.evaluation.results import ResultRecord, read_records
from oostraj_bench.evaluation.scores import Score

REPO = Path(__file__).resolve().parents[2]


def _rec(name: str, seed: int, strata: dict[str, tuple[float, int]], task: str = "t", model: str | None = None,
         config: dict | None = None, scene_means: tuple[float, ...] | None = None) -> ResultRecord:
    """A record whose SUM is the window-weighted mean of its ``agent_type`` strata."""
    n = sum(c for _, c in strata.values())
    mean = sum(m * c for m, c in strata.values()) / n
    est = lambda m, k: {"mean": m, "lo": m - 1, "hi": m + 1, "n_windows": k, "n_scenes": 3}
    sc = {"n_windows": n, "n_scenes": 3, "metrics": {"sum": est(mean, n), "mse_d": est(mean / 2, n), "mse_p": est(mean / 2, n)},
          "strata": {"agent_type": {lab: {"sum": est(m, c)} for lab, (m, c) in strata.items()}}}
    if scene_means is not None:
        sc["per_scene"] = {f"s{i}": [m * 10, 10] for i, m in enumerate(scene_means)}
    return ResultRecord(task=task, task_hash="ab" * 32, model=model or f"pkg.m:{name}", name=name, config=config or {},
                        seed=seed, score=Score.from_dict(sc), timing={}, peak_rss_mb=1.0, n_windows={"test": n},
                        package_version="0", git_commit="x", date="2024-01-01", extra={})


def test_the_strata_of_a_multi_seed_row_are_the_mean_over_its_seeds() -> None:
    recs = [_rec("A", 0, {"pedestrian": (10.0, 30), "vehicle": (40.0, 10)}),
            _rec("A", 1, {"pedestrian": (30.0, 30), "vehicle": (20.0, 10)})]
    (board,) = group_rows(recs)
    (row,) = board.rows
    assert stratum_sum(row, "agent_type", "pedestrian") == (20.0, 30)
    assert stratum_sum(row, "agent_type", "vehicle") == (30.0, 10)
    head, body = strata_table(board.rows)
    assert head == ["agent_type=vehicle", "agent_type=pedestrian"] and body == [("A", ["30.0 (10)", "20.0 (30)"])]
    # the strata's window-weighted mean is the headline
    assert (20.0 * 30 + 30.0 * 10) / 40 == pytest.approx(row.value("sum")[0])
    # a seed without the stratum: n/a, not the other seeds' mean
    recs.append(_rec("A", 2, {"pedestrian": (5.0, 40)}))
    (board,) = group_rows(recs)
    assert stratum_sum(board.rows[0], "agent_type", "vehicle") is None


def test_every_published_rows_strata_agree_with_its_headline() -> None:
    """Issue 26, item 1: on synth-urban-static-v2 the strata of 14 of 25 rows were seed 0's while the
    headline is the mean over seeds (OOSTraj 38.4 against 65.2)."""
    recs, problems = read_records(REPO / "leaderboard" / "results")
    assert not problems
    checked = 0
    for board in group_rows(recs):
        for row in board.rows:
            n_test = row.records[0].score.n_windows
            for kind in BOARD_STRATA:
                labels = {lab for r in row.records for lab in r.score.strata.get(kind, {})}
                got = [stratum_sum(row, kind, lab) for lab in labels]
                if not got or any(g is None for g in got) or sum(g[1] for g in got) != n_test:
                    continue            # a kind that does not split every test window
                weighted = sum(m * k for m, k in got) / n_test
                assert weighted == pytest.approx(row.value("sum")[0], rel=1e-6), (board.title, row.label, kind)
                checked += len(row.records) > 1
    assert checked > 100
