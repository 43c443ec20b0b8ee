"""Plans: a model's own seeds override the plan's (deterministic baselines run once, learned
models on several seeds), and every seed list is checked."""

from __future__ import annotations

from pathlib import Path

import pytest

from oostraj_bench.infra.errors import ConfigError
from oostraj_bench.evaluation.plan import parse_plan
from oostraj_bench.evaluation.run_plan import run_plan
from oostraj_bench.evaluation.results import read_records


def test_a_models_own_seeds_override_the_plans(tiny_dataset: Path, tmp_path: Path) -> None:
    plan = parse_plan({"tasks": ["tiny-test"], "seeds": [0, 1],
                       "model": [{"name": "Floor", "model": "baselines.constant:MeanBox", "seeds": [3]},
                                 {"name": "Sensor", "model": "baselines.constant:SensorConstant"}]})
    assert plan.seeds_of(plan.model("Floor")) == (3,) and plan.seeds_of(plan.model("Sensor")) == (0, 1)
    n = run_plan(plan, tmp_path / "res", {"tiny-test": str(tiny_dataset)}, progress=False, n_boot=10, log=lambda *_: None)
    recs, bad = read_records(tmp_path / "res")
    assert n == 3 and not bad
    assert sorted((r.name, r.seed) for r in recs) == [("Floor", 3), ("Sensor", 0), ("Sensor", 1)]
    assert run_plan(plan, tmp_path / "res", {"tiny-test": str(tiny_dataset)}, progress=False, n_boot=10,
                    log=lambda *_: None) == 0  # resumes: nothing left to do


@pytest.mark.parametrize("seeds", [[], [1, 1], [-1], ["0"], 2, [True]])
def test_bad_seed_lists_are_refused(seeds) -> None:
    for raw in ({"tasks": ["t"], "seeds": seeds, "model": [{"name": "m", "model": "a:B"}]},
                {"tasks": ["t"], "model": [{"name": "m", "model": "a:B", "seeds": seeds}]}):
        with pytest.raises(ConfigError, match="seeds: expected a list of distinct integers in"):
            parse_plan(raw)
