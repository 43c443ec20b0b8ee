"""Submission bundles: one directory that holds everything a maintainer needs to put a model on
the board and to check it first (``oostraj submit``, then ``oostraj verify BUNDLE``).

Layout (written atomically)::

    BUNDLE/
      submission.toml      the model card: name, authors, description, inputs used, training data,
                           parameter count, training compute, code link, licence
      config.json          the model's config (its constructor's keyword arguments)
      environment.json     Python, the numerical stack's versions, the package version, the git
                           commit, numpy's CPU dispatch
      records/             the record of each seed, as ``oostraj evaluate`` writes them
      checkpoints/seedN/   the fitted model of seed N (a model with save/load), scored from there
      predictions/FILE     or: the predictions file scored (a predictions-file submission)

The card's human fields come from ``--card FILE`` (TOML, the keys of :data:`CARD_FIELDS`); the
measured ones (training data, parameter count, training compute) are filled in here.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from oostraj_bench.evaluation.results import ResultRecord, write_record
from oostraj_bench.infra.atomic import atomic_directory
from oostraj_bench.infra.errors import ConfigError, DataError

CARD = "submission.toml"
#: The card's fields a submitter writes (``--card``), with what each should say.
CARD_FIELDS = {
    "name": "the row's name on the board",
    "authors": "who made the model",
    "description": "what the model does, in a sentence or two",
    "inputs_used": "which Inputs fields the model reads (e.g. target_sensor, context_box, camera_K)",
    "code": "a link to the model's source",
    "licence": "the licence of the code and the checkpoint",
}
BUNDLE_FORMAT = "oostraj-bundle/1"


def is_bundle(path: Path) -> bool:
    """Whether ``path`` is a bundle directory (it holds ``submission.toml`` and ``records/``)."""
    return (path / CARD).is_file() and (path / "records").is_dir()


def read_card(path: str | Path | None) -> dict[str, str]:
    """The human fields of a card file (TOML); missing ones are empty strings. Unknown keys and
    non-string values are one :class:`ConfigError` line naming the file and the key."""
    if path is None:
        return {k: "" for k in CARD_FIELDS}
    import tomllib

    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"--card {p}: not a readable TOML file ({exc})") from None
    for k, v in raw.items():
        if k not in CARD_FIELDS:
            raise ConfigError(f"--card {p}: unknown key {k!r} (expected {', '.join(CARD_FIELDS)})")
        if not isinstance(v, str):
            raise ConfigError(f"--card {p}: {k}: expected a string, got {type(v).__name__}")
    return {k: raw.get(k, "") for k in CARD_FIELDS}


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return json.dumps(str(v), ensure_ascii=False)   # a TOML basic string is a JSON string


def card_text(card: dict[str, Any]) -> str:
    """The card as TOML (top-level keys, in order, with a comment naming what each human one says)."""
    lines = [f"# oostraj-bench submission card ({BUNDLE_FORMAT})"]
    measured = False
    for k, v in card.items():
        if k in CARD_FIELDS:
            lines.append(f"# {CARD_FIELDS[k]}")
        elif not measured:
            lines.append("# filled in by oostraj submit (parameter_count -1: the model holds no network)")
            measured = True
        lines.append(f"{k} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"


def parameter_count(model: Any) -> int | None:
    """The number of parameters of the torch modules a model holds as attributes (None: no network)."""
    total, found = 0, False
    for v in vars(model).values():
        params = getattr(v, "parameters", None)
        if callable(params) and hasattr(v, "state_dict"):
            total += sum(int(p.numel()) for p in params())
            found = True
    return total if found else None


def _measured(task: Any, records: list[ResultRecord], n_params: int | None) -> dict[str, Any]:
    fit_cpu = sum(float(r.timing.get("fit_cpu_s", 0.0)) for r in records)
    fit_wall = sum(float(r.timing.get("fit_wall_s", 0.0)) for r in records)
    return {"task": task.task, "data": task.dataset.meta.content_hash,
            "training_data": f"the {task.task} train split ({len(task.train)} windows) and val split "
                             f"({len(task.val)} windows) of data {task.dataset.meta.content_hash[:12]}",
            "parameter_count": -1 if n_params is None else n_params,
            "training_compute": {"fit_cpu_s": round(fit_cpu, 1), "fit_wall_s": round(fit_wall, 1),
                                 "seeds": len(records)},
            "seeds": ",".join(str(r.seed) for r in records)}


def make_bundle(task: Any, out: str | Path, *, model: str | None = None, config: dict[str, Any] | None = None,
                checkpoint: str | Path | None = None, predictions: str | Path | None = None,
                seeds: list[int] | tuple[int, ...] = (0,), card: dict[str, str] | None = None,
                n_boot: int = 1000, bootstrap_seed: int | None = None) -> list[ResultRecord]:
    """Write the bundle of one submission on ``task`` into ``out`` (atomically; see the module
    docstring): a model fitted per seed (kept as a checkpoint where it has save/load), a
    checkpoint scored, or a predictions file scored. Return its records.

    Exactly one of ``model``, ``checkpoint`` and ``predictions``; ``seeds`` with ``model`` only.
    """
    from oostraj_bench.evaluation.checkpoint import read_meta
    from oostraj_bench.evaluation.fitting import load_checkpoint
    from oostraj_bench.evaluation.harness import evaluate, score_predictions
    from oostraj_bench.infra.provenance import created_with
    from oostraj_bench.evaluation.fitting import git_commit

    if sum(x is not None for x in (model, checkpoint, predictions)) != 1:
        raise ConfigError("submit: give exactly one of --model, --checkpoint, --predictions")
    card = dict(card or read_card(None))
    records: list[ResultRecord] = []
    n_params = None
    with atomic_directory(Path(out)) as tmp:
        rec_dir = tmp / "records"
        if predictions is not None:
            src = Path(predictions)
            if not src.is_file():
                raise DataError(f"--predictions {src}: no such file")
            (tmp / "predictions").mkdir()
            shutil.copy2(src, tmp / "predictions" / src.name)
            rec = score_predictions(task, tmp / "predictions" / src.name, name=card["name"] or src.stem,
                                    n_boot=n_boot, bootstrap_seed=bootstrap_seed)
            records.append(rec)
            config = rec.config
        elif checkpoint is not None:
            meta = read_meta(checkpoint)
            kept = tmp / "checkpoints" / f"seed{meta.seed}"
            shutil.copytree(checkpoint, kept)
            records.append(evaluate(task, None, checkpoint=kept, name=card["name"] or None, n_boot=n_boot,
                                    bootstrap_seed=bootstrap_seed))
            config = dict(meta.config)
            n_params = parameter_count(load_checkpoint(task, kept)[0])
        else:
            from oostraj_bench.evaluation.fitting import load_model_class

            cls = load_model_class(model)
            keeps = callable(getattr(cls, "save", None)) and callable(getattr(cls, "load", None))
            config = dict(config or {})
            for seed in seeds:
                kept = tmp / "checkpoints" / f"seed{seed}" if keeps else None
                records.append(evaluate(task, model, config, seed=seed, name=card["name"] or None, n_boot=n_boot,
                                        bootstrap_seed=bootstrap_seed, keep=kept))
            if keeps:
                n_params = parameter_count(load_checkpoint(task, tmp / "checkpoints" / f"seed{seeds[0]}")[0])
        for rec in records:
            write_record(rec_dir, rec)
        card["name"] = card["name"] or records[0].name
        card["model"] = records[0].model
        card.update(_measured(task, records, n_params))
        (tmp / CARD).write_text(card_text(card), encoding="utf-8")
        (tmp / "config.json").write_text(json.dumps(config, indent=1, sort_keys=True) + "\n", encoding="utf-8")
        env = {**created_with(), "git_commit": git_commit(), "format": BUNDLE_FORMAT}
        (tmp / "environment.json").write_text(json.dumps(env, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return records


def bundle_checkpoint(bundle: Path, rec: ResultRecord) -> Path | None:
    """The checkpoint of ``rec``'s seed in ``bundle`` where there is one."""
    ck = bundle / "checkpoints" / f"seed{rec.seed}"
    return ck if ck.is_dir() else None
