"""The checks the ``oostraj`` commands share, made before any work: outputs that can be written
(and, with ``--overwrite``, replaced only where oostraj wrote them), the cache's home, seeds,
and a task config's name."""

from __future__ import annotations

from typing import Any

from oostraj_bench.cli_parser import SEED_MAX
from oostraj_bench.infra.errors import ConfigError


def free_or_replaceable(out: str, overwrite: bool, what: str) -> None:
    """Refuse ``--out`` before any work: occupied without ``--overwrite``, or with it something
    other than a ``what`` (``dataset`` or ``checkpoint``) oostraj wrote (never deleted)."""
    from oostraj_bench.infra.atomic import check_replaceable, occupied

    if not overwrite:
        if occupied(out):
            raise ConfigError(f"{out}: already exists (use --overwrite to replace it)")
        return
    if what == "dataset":
        from oostraj_bench.data.storage import is_dataset_dir as recognise
    else:
        from oostraj_bench.evaluation.checkpoint import is_checkpoint_dir as recognise
    check_replaceable(out, recognise, f"a {what}")


def parse_seeds(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ConfigError(f"--seeds {text!r}: expected comma-separated integers, e.g. 0,1,2") from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds {text!r}: expected distinct comma-separated integers, e.g. 0,1,2")
    if min(seeds) < 0 or max(seeds) > SEED_MAX:
        raise ConfigError(f"--seeds {text!r}: seeds must be integers in [0, {SEED_MAX}]")
    return seeds


def real_data_hint(task_id: str) -> str:
    """What to say of a real-data task (no producer): it cannot be generated; how to import it."""
    kind, _, protocol = task_id.partition("-")
    return (f"task {task_id!r} uses real data that cannot be generated: import it with 'oostraj import {kind} ROOT "
            f"--out DIR --protocol {protocol or 'paper'}' and pass --data DIR")


def writable_results(results: str) -> None:
    """``--results``: a writable directory (or one that can be created), checked before the work."""
    from oostraj_bench.infra.writable import ensure_writable_dir

    ensure_writable_dir(results, "--results")


def writable_output(out: str | None, option: str, directory: bool = False) -> None:
    """An output file (or, with ``directory``, a directory written atomically) that can be
    written, checked before the work; None (the option not given) passes."""
    from oostraj_bench.infra.writable import ensure_writable_file, ensure_writable_target

    if out is not None:
        (ensure_writable_target if directory else ensure_writable_file)(out, option)


def check_cache(task_id: str | None, data: str | None) -> None:
    """Before the work: where a registered synthetic task's data comes from the cache and is not
    there yet, ``$OOSTRAJ_HOME`` must be a writable directory to generate it into."""
    from oostraj_bench.data.tasks import cache_path, home, read_task_config
    from oostraj_bench.evaluation.catalogue import default_registry
    from oostraj_bench.infra.writable import ensure_writable_dir

    reg = default_registry()
    if data is not None or task_id is None or not reg.has(task_id) or not reg.get(task_id).producer:
        return  # load_task reports these cases itself
    spec = reg.get(task_id)
    if not (cache_path(task_id, read_task_config(spec)) / "dataset.json").is_file():
        ensure_writable_dir(home(), "$OOSTRAJ_HOME")


def config_task_name(config: dict[str, Any], path: str, default: str | None = None) -> str:
    """The task name of a config file (``[task] name``, else ``default``), checked as a name and
    refused where it is a registered task's name but not that task's config (an edited config is
    a custom task)."""
    from oostraj_bench.evaluation.catalogue import check_official
    from oostraj_bench.infra.names import check_task_name

    task = config.get("task")
    name = task.get("name") if isinstance(task, dict) else None
    if not isinstance(name, str) and default is not None:
        name = default
    check_task_name(name, f"{path}: task.name")
    check_official(name, config, path)
    return name
