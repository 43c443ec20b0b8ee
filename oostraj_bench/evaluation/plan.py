"""Evaluation plans: many (model, config) entries x tasks x seeds, run as one resumable job
(:mod:`~oostraj_bench.evaluation.run_plan`), and the paper-style tables rendered from their
records (:mod:`~oostraj_bench.board.plan_tables`). This module parses them.

A plan is TOML::

    tasks = ["synth-urban-static-v1"]
    seeds = [0, 1, 2]

    [[model]]
    name = "OOSTraj"                      # the record's display name
    model = "baselines.learned:OOSTraj"   # module:Class
    config = { vpp = "linear" }           # keyword arguments (optional)
    seeds = [0, 1, 2]                     # optional: this model's seeds instead of the plan's
    control = "shuffled-target"           # optional: score it under a control (the name ends
                                          # with the control's suffix, as its records' do)

    [[table]]
    id = "table1"
    title = "Table 1: quantitative comparison"
    rows = ["OOSTraj"]                    # model names, in order
    references = ["CalibratedPinhole"]    # optional: other records' names, shown for context

``oostraj run-plan`` evaluates every entry that has no record yet (so a stopped run resumes);
``oostraj leaderboard --plan`` adds the tables, each cell the mean +- standard deviation over
the seeds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from oostraj_bench.infra.config import load_config_file
from oostraj_bench.infra.errors import ConfigError
from oostraj_bench.infra.names import canonical_model
from oostraj_bench.evaluation.controls import CONTROL_SUFFIX


@dataclass(frozen=True)
class PlanModel:
    """One entry: a display name, ``module:Class`` and its config."""

    name: str
    model: str
    config: dict[str, Any] = field(default_factory=dict)
    seeds: tuple[int, ...] | None = None  # None: the plan's seeds
    #: A control to score it under (:mod:`~oostraj_bench.evaluation.controls`; "": none). The
    #: entry's name then ends with the control's suffix, as its records' names do.
    control: str = ""


@dataclass(frozen=True)
class PlanTable:
    """A table of the board: an id, a title, a note, and the model names of its rows."""

    id: str
    title: str
    rows: tuple[str, ...]
    note: str = ""
    references: tuple[str, ...] = ()


@dataclass(frozen=True)
class Plan:
    """The parsed plan."""

    tasks: tuple[str, ...]
    seeds: tuple[int, ...]
    models: tuple[PlanModel, ...]
    tables: tuple[PlanTable, ...]

    def model(self, name: str) -> PlanModel:
        return next(m for m in self.models if m.name == name)

    def seeds_of(self, m: PlanModel) -> tuple[int, ...]:
        """The seeds ``m`` is evaluated with: its own, else the plan's."""
        return self.seeds if m.seeds is None else m.seeds


def _keys(d: dict, where: str, allowed: set[str], required: set[str]) -> None:
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (expected {sorted(allowed)})")
    missing = sorted(required - set(d))
    if missing:
        raise ConfigError(f"{where}: missing key {missing[0]!r}")


def _seed_list(seeds: Any, where: str) -> list[int]:
    if (not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and not isinstance(s, bool)
                                                                and 0 <= s < 2**32 for s in seeds)
            or len(set(seeds)) != len(seeds)):
        raise ConfigError(f"{where}: expected a list of distinct integers in [0, 4294967295]")
    return seeds


def parse_plan(raw: dict[str, Any], where: str = "plan") -> Plan:
    """Validate a plan dict; every problem is one :class:`ConfigError` naming the key."""
    _keys(raw, where, {"tasks", "seeds", "model", "table"}, {"tasks", "model"})
    tasks = raw["tasks"]
    if not isinstance(tasks, list) or not tasks or not all(isinstance(t, str) for t in tasks):
        raise ConfigError(f"{where}: tasks: expected a non-empty list of task ids")
    seeds = _seed_list(raw.get("seeds", [0]), f"{where}: seeds")
    models = []
    for i, m in enumerate(raw["model"] if isinstance(raw["model"], list) else []):
        w = f"{where}: model[{i}]"
        if not isinstance(m, dict):
            raise ConfigError(f"{w}: expected a table")
        _keys(m, w, {"name", "model", "config", "seeds", "control"}, {"name", "model"})
        if not isinstance(m.get("config", {}), dict):
            raise ConfigError(f"{w}: config: expected a table")
        for key in ("name", "model"):
            if not isinstance(m[key], str) or not m[key]:
                raise ConfigError(f"{w}: {key}: expected a non-empty string, got {m[key]!r}")
        own = tuple(_seed_list(m["seeds"], f"{w}: seeds")) if "seeds" in m else None
        control = m.get("control", "")
        if control:
            if control not in CONTROL_SUFFIX:
                raise ConfigError(f"{w}: control: expected one of {sorted(CONTROL_SUFFIX)}, got {control!r}")
            if not m["name"].endswith(CONTROL_SUFFIX[control]):
                raise ConfigError(f"{w}: name: a control's entry is named like its records, ending with "
                                  f"{CONTROL_SUFFIX[control]!r}, got {m['name']!r}")
        # the canonical (short) model name, as records write it, so that tables find their records
        models.append(PlanModel(m["name"], canonical_model(m["model"]), dict(m.get("config", {})), own, control))
    if not models:
        raise ConfigError(f"{where}: model: expected at least one [[model]] table")
    names = [m.name for m in models]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"{where}: model name {dup[0]!r} appears twice")
    if len(set(tasks)) != len(tasks):
        raise ConfigError(f"{where}: tasks: a task appears twice")
    tables = []
    raw_tables = raw.get("table", [])
    if not isinstance(raw_tables, list):
        raise ConfigError(f"{where}: table: expected [[table]] entries (a list of tables)")
    for i, t in enumerate(raw_tables):
        w = f"{where}: table[{i}]"
        if not isinstance(t, dict):
            raise ConfigError(f"{w}: expected a table")
        _keys(t, w, {"id", "title", "rows", "note", "references"}, {"id", "title", "rows"})
        for key in ("id", "title"):
            if not isinstance(t[key], str) or not t[key]:
                raise ConfigError(f"{w}: {key}: expected a non-empty string, got {t[key]!r}")
        if not isinstance(t["rows"], list) or not all(isinstance(r, str) for r in t["rows"]):
            raise ConfigError(f"{w}: rows: expected a list of model names")
        if len(set(t["rows"])) != len(t["rows"]):
            raise ConfigError(f"{w}: rows: a model appears twice")
        bad = [r for r in t["rows"] if r not in names]
        if bad:
            raise ConfigError(f"{w}: rows: {bad[0]!r} is not a model of the plan")
        refs = t.get("references", [])
        if not isinstance(refs, list) or not all(isinstance(r, str) for r in refs):
            raise ConfigError(f"{w}: references: expected a list of record names")
        if not isinstance(t.get("note", ""), str):
            raise ConfigError(f"{w}: note: expected a string")
        tables.append(PlanTable(t["id"], t["title"], tuple(t["rows"]), t.get("note", ""), tuple(refs)))
    ids = [t.id for t in tables]
    if len(set(ids)) != len(ids):
        raise ConfigError(f"{where}: table ids: {sorted({i for i in ids if ids.count(i) > 1})[0]!r} appears twice")
    return Plan(tuple(tasks), tuple(seeds), tuple(models), tuple(tables))


def load_plan(path: str | Path) -> Plan:
    """Read and validate a plan file (TOML or JSON)."""
    return parse_plan(load_config_file(path), str(path))
