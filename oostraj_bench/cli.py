"""The ``oostraj`` command line: tasks, generate, evaluate, leaderboard, info, plot.

Every user error is printed as one line ``oostraj: error: ...`` on stderr with exit status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any, NoReturn
from pathlib import Path

from oostraj_bench.infra.errors import ConfigError, OostrajError


def _cmd_tasks(args: argparse.Namespace) -> int:
    from oostraj_bench.evaluation.catalogue import default_registry

    reg = default_registry()
    width = max(len(i) for i in reg.ids())
    for tid in reg.ids():
        spec = reg.get(tid)
        note = f" (deprecated: {spec.deprecated})" if spec.deprecated else ""
        print(f"{tid:<{width}}  {spec.summary}{note}")
    return 0


def _cmd_generate(args: argparse.Namespace) -> int:
    from oostraj_bench.infra.config import load_config_file
    from oostraj_bench.infra.names import check_task_name
    from oostraj_bench.data.tasks import cache_path, read_task_config, resolve
    from oostraj_bench.evaluation.catalogue import SYNTHETIC_PRODUCER, check_official, default_registry

    if (args.task is None) == (args.config is None):
        raise ConfigError("generate: give either a TASK or --config FILE")
    backend = _backend_kwargs(args)
    if args.config is not None:
        config = load_config_file(args.config)
        task = config.get("task")
        name = task.get("name") if isinstance(task, dict) and isinstance(task.get("name"), str) else Path(args.config).stem
        check_task_name(name, f"{args.config}: task.name")
        check_official(name, config, args.config)
        producer = SYNTHETIC_PRODUCER
    else:
        spec = default_registry().get(args.task)
        if not spec.producer:
            raise ConfigError(f"generate {spec.id}: {real_data_hint(spec.id)}")
        config, producer, name = read_task_config(spec), spec.producer, spec.id
    if args.out is not None:
        _writable_output(args.out, "--out", directory=True)
    else:
        from oostraj_bench.data.tasks import home
        from oostraj_bench.infra.writable import ensure_writable_dir

        ensure_writable_dir(home(), "$OOSTRAJ_HOME")
    out = Path(args.out) if args.out else cache_path(name, config)
    _free_or_replaceable(str(out), args.overwrite, "dataset")
    digest = resolve(producer)(config, out, workers=args.workers, progress=not args.no_progress,
                               overwrite=args.overwrite, **backend)
    print(f"wrote {out} (content hash {digest})")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from oostraj_bench.infra.config import load_config_file
    from oostraj_bench.evaluation.harness import evaluate_and_write
    from oostraj_bench.evaluation.task_data import load_task

    if (args.model is None) == (args.checkpoint is None) and args.model is None:
        raise ConfigError("evaluate: give --model module:Class, or --checkpoint DIR from 'oostraj train'")
    if args.checkpoint is not None and (args.config or args.seeds):
        raise ConfigError("evaluate --checkpoint: the checkpoint's own config and seed are used; drop --config/--seeds")
    config = load_config_file(args.config) if args.config else {}
    seeds = _seeds(args.seeds) if args.seeds else [args.seed]
    _writable_results(args.results)
    _check_cache(args.task, args.data)
    task = load_task(args.task, data=args.data, workers=args.workers, progress=not args.no_progress)
    sums = []
    for seed in seeds:
        rec, path = evaluate_and_write(task, args.model, args.results, config=config, seed=seed,
                                       name=args.name, n_boot=args.n_boot, checkpoint=args.checkpoint,
                                       bootstrap_seed=args.bootstrap_seed)
        sums.append(rec.score.mean("sum"))
        print(_summary(rec, path))
    if len(seeds) > 1:
        print(f"over {len(seeds)} seeds: SUM mean {sum(sums) / len(sums):.2f}, min {min(sums):.2f}, max {max(sums):.2f}")
    return 0


def _free_or_replaceable(out: str, overwrite: bool, what: str) -> None:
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


def _cmd_train(args: argparse.Namespace) -> int:
    from oostraj_bench.infra.config import load_config_file
    from oostraj_bench.evaluation.fitting import train
    from oostraj_bench.evaluation.task_data import load_task

    config = load_config_file(args.config) if args.config else {}
    _writable_output(args.out, "--out", directory=True)
    _free_or_replaceable(args.out, args.overwrite, "checkpoint")
    _check_cache(args.task, args.data)
    task = load_task(args.task, data=args.data, workers=args.workers, progress=not args.no_progress)
    meta = train(task, args.model, args.out, config=config, seed=args.seed, overwrite=args.overwrite)
    print(f"wrote {args.out} ({meta.model} on {meta.task}, data {meta.task_hash[:12]}, seed {meta.seed}, "
          f"fit {meta.timing['fit_wall_s']:.1f} s); score it with: oostraj evaluate --task {meta.task} "
          f"--checkpoint {args.out}")
    return 0


def _cmd_run_plan(args: argparse.Namespace) -> int:
    from oostraj_bench.evaluation.plan import load_plan
    from oostraj_bench.evaluation.run_plan import run_plan

    data = {}
    for item in args.data or []:
        if "=" not in item:
            raise ConfigError(f"--data {item!r}: expected TASK=DIR")
        k, v = item.split("=", 1)
        data[k] = v
    backend = _backend_kwargs(args)
    plan = load_plan(args.plan)  # seeds are checked (>= 0) by the plan's parser
    _writable_results(args.results)
    for task_id in plan.tasks:
        if not args.tasks or task_id in args.tasks.split(","):
            _check_cache(task_id, data.get(task_id))
    n = run_plan(plan, args.results, data, set(args.only.split(",")) if args.only else None,
                 progress=not args.no_progress, n_boot=args.n_boot, bootstrap_seed=args.bootstrap_seed,
                 tasks=set(args.tasks.split(",")) if args.tasks else None, workers=args.workers,
                 threads=args.threads, checkpoints=args.checkpoints,
                 keep=set(args.keep.split(",")) if args.keep else None, **backend)
    print(f"{n} evaluation{'' if n == 1 else 's'} run into {args.results}")
    return 0


def _cmd_import(args: argparse.Namespace) -> int:
    from oostraj_bench.infra.config import load_config_file

    from oostraj_bench.datasets.registry import get_importer, run_import

    imp = get_importer(args.source)
    kind = args.kind or imp.kinds[0]
    if kind not in imp.kinds:
        raise ConfigError(f"--kind {kind}: the {imp.name} importer reads {', '.join(imp.kinds)}")
    if args.config:
        config = load_config_file(args.config)
        if args.protocol:
            config.setdefault("protocol", {})["name"] = args.protocol
        from oostraj_bench.infra.names import check_task_name
        from oostraj_bench.evaluation.catalogue import check_official

        task = config.get("task")
        name = task.get("name") if isinstance(task, dict) else None
        check_task_name(name, f"{args.config}: task.name")
        check_official(name, config, args.config)
    else:
        from oostraj_bench.data.tasks import read_task_config
        from oostraj_bench.evaluation.catalogue import default_registry

        config = read_task_config(default_registry().get(imp.default_task(kind, args.protocol or "paper")))
    options = {"camera_pose": args.camera_pose, "kind": kind if "kind" in imp.options else None}
    _writable_output(args.out, "--out", directory=True)
    _free_or_replaceable(args.out, args.overwrite, "dataset")
    try:
        digest = run_import(imp.name, args.root, args.out, config, overwrite=args.overwrite,
                            progress=not args.no_progress, **options)
    except FileExistsError:
        raise ConfigError(f"{args.out}: already exists (use --overwrite to replace it)") from None
    print(f"wrote {args.out} (task {config['task']['name']}, content hash {digest[:12]}); evaluate with "
          f"--task {config['task']['name']} --data {args.out}")
    from oostraj_bench.data.storage import read_meta

    for line in _import_summary(read_meta(args.out).extra):
        print(line)
    return 0


def _import_summary(extra: dict) -> list[str]:
    """What an import applied and skipped, from ``dataset.json`` ``extra``, one line each."""
    out = []
    skipped = extra.get("skipped_sensor_rows") or {}
    if skipped:
        out.append(f"skipped {sum(skipped.values())} rows of unknown sensor tags "
                   f"({', '.join(f'{k} {v}' for k, v in sorted(skipped.items()))}), as the Vi-Fi tools do")
    offs = extra.get("clock_offsets_s") or {}
    if offs:
        out.append(f"corrected the clocks of {sum(len(v) for v in offs.values())} phones in {len(offs)} sequences "
                   f"from {extra.get('clock_offset_table')}")
    if extra.get("camera_pose"):
        out.append(f"static camera from {len(extra['camera_pose'])} pose files; the true-camera reference uses "
                   f"{extra['reference']['from']} (real data has no world truth to tune it on)")
    if extra.get("label_step", 1) > 1:
        out.append(f"labels every {extra['label_step']} frames: read as a sequence of the labelled frames")
    return out


def _cmd_export(args: argparse.Namespace) -> int:
    from oostraj_bench.datasets.oostraj_pkl import export_oostraj_pkl

    _writable_output(args.out, "--out")
    types = tuple(t.strip() for t in args.types.split(",") if t.strip())
    sm = export_oostraj_pkl(args.dataset, args.out, length=args.length, stride=args.stride, n_subjects=args.subjects,
                            seed=args.seed, types=types, min_visible=args.min_visible)
    print(f"wrote {args.out} in the released code's vifi_data.pkl layout: {sm.n_windows} windows of {sm.length} frames, "
          f"{sm.subjects} {'/'.join(types)} subjects seen in each; first the {sm.n_test} test windows (of "
          f"{sm.test_available}, the released code's evaluation set: its first 80%), then {sm.n_train} train windows "
          f"(of {sm.train_available})")
    return 0


def _summary(rec, path: Path) -> str:
    """One line for a written record: its headline figures and where it went."""
    m = rec.score.metrics
    return (f"{rec.task} {rec.name} seed {rec.seed}: SUM {m['sum'].mean:.2f} "
            f"[{m['sum'].lo:.2f}, {m['sum'].hi:.2f}]  MSE-D {m['mse_d'].mean:.2f}  "
            f"MSE-P {m['mse_p'].mean:.2f}  ADE-P {m['ade_p'].mean:.1f} px  "
            f"({m['sum'].n_windows} test windows scored) -> {path}")


def _seeds(text: str) -> list[int]:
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


def _writable_results(results: str) -> None:
    """``--results``: a writable directory (or one that can be created), checked before the work."""
    from oostraj_bench.infra.writable import ensure_writable_dir

    ensure_writable_dir(results, "--results")


def _writable_output(out: str | None, option: str, directory: bool = False) -> None:
    """An output file (or, with ``directory``, a directory written atomically) that can be
    written, checked before the work; None (the option not given) passes."""
    from oostraj_bench.infra.writable import ensure_writable_file, ensure_writable_target

    if out is not None:
        (ensure_writable_target if directory else ensure_writable_file)(out, option)


def _check_cache(task_id: str | None, data: str | None) -> None:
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


def _cmd_reference(args: argparse.Namespace) -> int:
    from oostraj_bench.evaluation.harness import evaluate_reference
    from oostraj_bench.evaluation.task_data import load_task
    from oostraj_bench.evaluation.results import write_record

    _writable_results(args.results)
    _check_cache(args.task, args.data)
    task = load_task(args.task, data=args.data, progress=not args.no_progress)
    rec = evaluate_reference(task, seed=args.seed, n_boot=args.n_boot, bootstrap_seed=args.bootstrap_seed)
    print(_summary(rec, write_record(args.results, rec)))
    return 0


def _cmd_export_inputs(args: argparse.Namespace) -> int:
    from oostraj_bench.evaluation.task_data import load_task
    from oostraj_bench.evaluation.submission import export_inputs

    if Path(args.out).suffix != ".npz":
        raise ConfigError(f"--out {args.out}: expected a .npz file")
    if args.with_truth and args.split == "test":
        raise ConfigError("--with-truth: the test split's truth is never exported (it is what the board scores); "
                          "use --split train or --split val")
    _writable_output(args.out, "--out")
    _check_cache(args.task, args.data)
    task = load_task(args.task, data=args.data, progress=not args.no_progress)
    windows = {"train": task.train, "val": task.val, "test": task.test}[args.split]
    out = export_inputs(windows.inputs, task.dataset.meta.content_hash, args.out,
                        truth=windows.truth if args.with_truth else None, split=args.split)
    print(f"wrote {out} ({len(windows)} {args.split} windows, {'with' if args.with_truth else 'no'} truth; "
          f"task hash {task.dataset.meta.content_hash[:12]})")
    return 0


def _cmd_score(args: argparse.Namespace) -> int:
    from oostraj_bench.evaluation.harness import score_predictions
    from oostraj_bench.evaluation.task_data import load_task
    from oostraj_bench.evaluation.results import write_record

    _writable_results(args.results)
    _check_cache(args.task, args.data)
    task = load_task(args.task, data=args.data, progress=not args.no_progress)
    rec = score_predictions(task, args.predictions, name=args.name, seed=args.seed, n_boot=args.n_boot,
                            bootstrap_seed=args.bootstrap_seed)
    print(_summary(rec, write_record(args.results, rec)))
    print(f"per-window protocol not checked ({rec.extra['protocol']['reason']}); the board marks this row")
    return 0


def _cmd_leaderboard(args: argparse.Namespace) -> int:
    from oostraj_bench.infra.atomic import write_text_atomic
    from oostraj_bench.board.markdown import render_markdown
    from oostraj_bench.evaluation.results import read_records

    _writable_output(args.out, "--out")
    _writable_output(args.html, "--html")
    records, problems = read_records(args.results)
    for p in problems:
        print(f"oostraj: warning: skipped {p}", file=sys.stderr)
    plan = None
    if args.plan:
        from oostraj_bench.evaluation.plan import load_plan

        plan = [load_plan(p) for p in args.plan]
    if args.html:
        from oostraj_bench.board.site import render_html

        write_text_atomic(args.html, render_html(records, problems, figures=Path(args.html).parent, plan=plan))
        print(f"wrote {args.html}")
    if args.out or not args.html:  # with --html alone, the page is the output: no Markdown on stdout
        md = render_markdown(records, problems, figures=Path(args.out).parent if args.out else None, plan=plan)
        if args.out:
            write_text_atomic(args.out, md)
            print(f"wrote {args.out} ({len(records)} records)")
        else:
            print(md)
    return 0


def _cmd_migrate(args: argparse.Namespace) -> int:
    from oostraj_bench.infra.errors import DataError
    from oostraj_bench.migrate import migrate_dataset, migrate_records

    if args.results and not Path(args.results).is_dir():
        raise DataError(f"--results {args.results}: results directory not found")
    for ds in args.dataset:
        mig = migrate_dataset(ds, dry_run=args.dry_run)
        state = ("would rewrite to" if args.dry_run else "rewrote to") if mig.rewrote_dataset else "already at"
        print(f"{ds}: {mig.task}: {state} identity v2 {mig.new[:12]} (v1 {mig.old[:12]})"
              + (" [dry run]" if args.dry_run else ""))
        if args.results:
            moved = migrate_records(args.results, mig, dry_run=args.dry_run)
            print(f"{args.results}: {len(moved)} records of {mig.task} moved from {mig.old[:12]} to {mig.new[:12]}"
                  + (" [dry run]" if args.dry_run else ""))
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    import json

    from oostraj_bench.data.dataset_info import dataset_info, format_info
    from oostraj_bench.data.storage import read_dataset

    info = dataset_info(read_dataset(args.dataset))
    print(json.dumps(info, indent=1) if args.json else format_info(info))
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from oostraj_bench.board.scene_plot import plot_scene
    from oostraj_bench.data.storage import read_dataset

    into_dir = args.out is not None and (args.out.endswith(("/", os.sep)) or os.path.isdir(args.out))
    if args.out is not None and not into_dir:
        if Path(args.out).suffix.lower() != ".png":
            raise ConfigError(f"--out {args.out}: expected a .png file (figures are written as PNG only), "
                              f"or a directory to write NAME-SCENE.png into")
        _writable_output(args.out, "--out")
    elif into_dir:
        from oostraj_bench.infra.writable import ensure_writable_dir

        ensure_writable_dir(args.out, "--out")
    ds = read_dataset(args.dataset)
    scene = args.scene or ds.meta.splits["test"][0]
    default = Path(f"{ds.meta.name}-{scene}.png")
    out = Path(args.out) / default if into_dir else Path(args.out) if args.out else default
    print(f"wrote {plot_scene(ds, scene, out, args.frame)}")
    return 0


def _progress_arg(s: argparse.ArgumentParser) -> None:
    s.add_argument("--no-progress", action="store_true", help="no progress bar")


def _data_arg(s: argparse.ArgumentParser, per_task: bool = False) -> None:
    if per_task:
        s.add_argument("--data", action="append", help="TASK=DIR: a dataset directory for a task (default: the cache)")
    else:
        s.add_argument("--data", help="a dataset directory of this task (default: the cache)")


def _task_arg(s: argparse.ArgumentParser) -> None:
    s.add_argument("--task", help="a task id (default with --data: the task the dataset names)")


def _bootstrap_args(s: argparse.ArgumentParser) -> None:
    s.add_argument("--n-boot", type=int, default=1000, help="bootstrap resamples for the intervals")
    s.add_argument("--bootstrap-seed", type=int, default=None,
                   help="seed of the scene bootstrap (default 0 for every run, whatever --seed)")


def _scoring_args(s: argparse.ArgumentParser) -> None:
    """The options shared by the commands that score a task's test windows without a model class."""
    _task_arg(s)
    s.add_argument("--seed", type=int, default=0, help="the run's seed (recorded; the bootstrap has its own)")
    s.add_argument("--results", action=StoreOnce, default="runs/results")
    _data_arg(s)
    _bootstrap_args(s)
    _progress_arg(s)


DEBUG_HELP = "on an error, also print the traceback (with the model's own frames) before the one-line message"


def _add_debug(p: argparse.ArgumentParser, sub: argparse._SubParsersAction) -> None:
    """``--debug`` on the main parser and on every subcommand (so it may come before or after it)."""
    p.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    for s in sub.choices.values():
        s.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=DEBUG_HELP)


#: Bounds of the numeric options, checked before any command runs: (attribute, option, minimum,
#: maximum or None). A seed is a 32-bit unsigned integer: every generator (numpy's, torch's) takes it.
SEED_MAX = 2**32 - 1
NUMERIC_BOUNDS = (("seed", "--seed", 0, SEED_MAX), ("n_boot", "--n-boot", 1, None), ("workers", "--workers", 1, None),
                  ("bootstrap_seed", "--bootstrap-seed", 0, SEED_MAX))


def _check_numbers(args: argparse.Namespace) -> None:
    """Refuse out-of-range numeric options (a negative or over-large seed, no bootstrap resample,
    no worker) in one line before any work."""
    for attr, option, low, high in NUMERIC_BOUNDS:
        value = getattr(args, attr, None)
        if value is not None and (value < low or (high is not None and value > high)):
            expected = f"an integer in [{low}, {high}]" if high is not None else f"an integer >= {low}"
            raise ConfigError(f"{option} {value}: expected {expected}")


class StoreOnce(argparse.Action):
    """An option that may be given once: a second ``--results`` no longer silently replaces the
    first (one line naming both)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        seen = f"_{self.dest}_given"
        if getattr(namespace, seen, False):
            parser.error(f"{option_string} given twice ({getattr(namespace, self.dest)!r} and {values!r}): give it once")
        setattr(namespace, self.dest, values)
        setattr(namespace, seen, True)


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``oostraj: error: ...``, exit status 2), like
    every other user error, instead of the usage block."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _backend_args(s: argparse.ArgumentParser, what: str, same: str) -> None:
    """``--backend local|ray`` and ``--ray-address`` (a Ray cluster to join)."""
    s.add_argument("--backend", choices=("local", "ray"), default="local",
                   help=f"where {what} run: worker processes here (local), or Ray tasks (ray): on the cluster "
                        f"--ray-address or $RAY_ADDRESS names, else on a local Ray with --workers CPUs; {same}")
    s.add_argument("--ray-address", help="with --backend ray: the cluster to join (HOST:PORT, ray://HOST:PORT "
                   "or auto; default $RAY_ADDRESS; none: start a loopback-only local Ray)")


def _backend_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """The backend choice of :func:`_backend_args`; ``--ray-address`` without ``--backend ray`` is refused."""
    from oostraj_bench.infra.ray_session import ray_address

    if args.ray_address is not None and args.backend != "ray":
        raise ConfigError("--ray-address: only with --backend ray")
    return {"backend": args.backend, "ray_address": ray_address(args.ray_address) if args.backend == "ray" else None}


def build_parser() -> argparse.ArgumentParser:
    from oostraj_bench.datasets.registry import IMPORTERS

    p = OneLineParser(prog="oostraj", description="oostraj-bench: out-of-sight trajectory prediction benchmark",
                                epilog="Every user error is one line 'oostraj: error: ...' on stderr, exit status 2; "
                                       "--debug (before or after the command) also prints its traceback.")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("tasks", help="list the registered tasks")
    s.set_defaults(fn=_cmd_tasks)

    s = sub.add_parser("generate", help="generate a synthetic task's dataset")
    s.add_argument("task", nargs="?", help="a registered task id (see 'oostraj tasks')")
    s.add_argument("--config", help="a task config TOML instead of a registered task")
    s.add_argument("--out", action=StoreOnce, help="dataset directory to write (default: the task's cache under $OOSTRAJ_HOME)")
    s.add_argument("--workers", type=int, default=1, help="worker processes (result does not depend on it)")
    _backend_args(s, "the scenes", "same bytes either way")
    s.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --out")
    _progress_arg(s)
    s.set_defaults(fn=_cmd_generate)

    s = sub.add_parser("train", help="fit a model on a task's train split (early stopping on val), keep a checkpoint")
    s.add_argument("model", help="module:Class, e.g. baselines.learned:OOSTraj")
    _task_arg(s)
    s.add_argument("--out", action=StoreOnce, required=True, help="checkpoint directory to write")
    s.add_argument("--config", help="model config (TOML or JSON): keyword arguments of the class")
    s.add_argument("--seed", type=int, default=0)
    _data_arg(s)
    s.add_argument("--workers", type=int, default=1, help="generation workers if the data is not cached")
    s.add_argument("--overwrite", action="store_true", help="replace an existing checkpoint at --out")
    _progress_arg(s)
    s.set_defaults(fn=_cmd_train)

    s = sub.add_parser("import", help="import a real dataset (Vi-Fi, JRDB raw files, or the paper's pickles)")
    s.add_argument("source", choices=sorted(IMPORTERS), help="; ".join(f"{k}: ROOT is {v.root}"
                                                                      for k, v in sorted(IMPORTERS.items())))
    s.add_argument("root", help="the data root (Vi-Fi: sequence folders; JRDB: the folder with labels/), or the .pkl")
    s.add_argument("--out", action=StoreOnce, required=True, help="dataset directory to write")
    s.add_argument("--protocol", choices=("paper", "clean"), help="split protocol (default: the config's, 'paper')")
    s.add_argument("--config", help="an import config TOML (default: the task's, e.g. vifi-paper)")
    s.add_argument("--kind", choices=("vifi", "jrdb"), help="oostraj-pkl: which pickle (vifi_data.pkl or jrdb.pkl)")
    s.add_argument("--camera-pose", help="vifi: a camera pose JSON (R_w2c, t_w2c in ECEF) for every sequence "
                   "without one of its own")
    s.add_argument("--overwrite", action="store_true")
    _progress_arg(s)
    s.set_defaults(fn=_cmd_import)

    s = sub.add_parser("export", help="write a dataset in another layout")
    s.add_argument("format", choices=("oostraj-pkl",), help="oostraj-pkl: the released code's vifi_data.pkl layout")
    s.add_argument("dataset", help="a dataset directory")
    s.add_argument("--out", action=StoreOnce, required=True, help="the .pkl file to write")
    s.add_argument("--seed", type=int, default=0, help="the seeded choices (subjects per window, windows kept)")
    s.add_argument("--types", default="pedestrian", help="agent types a subject may be, comma-separated "
                   "(default: pedestrian, as Vi-Fi; e.g. pedestrian,vehicle)")
    s.add_argument("--min-visible", type=float, default=1.0, help="share of a window's frames a subject must be "
                   "seen on (default 1: all); unseen frames are written as -1 boxes")
    s.add_argument("--length", type=int, default=200, help="frames per window (default 200: the released code's)")
    s.add_argument("--stride", type=int, default=50, help="frames between window starts (default 50)")
    s.add_argument("--subjects", type=int, default=3, help="subjects per window (default 3)")
    s.set_defaults(fn=_cmd_export)

    s = sub.add_parser("run-plan", help="evaluate every model x task x seed of a plan (TOML) lacking a record")
    s.add_argument("plan", help="a plan file, e.g. baselines/configs/paper_tables.toml")
    s.add_argument("--results", action=StoreOnce, default="runs/results", help="directory of result records")
    _data_arg(s, per_task=True)
    s.add_argument("--only", help="comma-separated model names of the plan")
    s.add_argument("--tasks", help="comma-separated task ids of the plan (default: all)")
    s.add_argument("--workers", type=int, default=1, help="fits side by side (and generation workers where a "
                   "task's data is not cached); the records do not depend on it")
    s.add_argument("--threads", type=int, default=1, help="torch threads of every fit (default 1; part of what "
                   "makes a record reproducible, noted in it)")
    s.add_argument("--keep", help="comma-separated model names of the plan whose seed-0 fits are kept as "
                   "checkpoints (with --checkpoints); an entry whose checkpoint is missing is refitted")
    s.add_argument("--checkpoints", help="directory of the kept checkpoints: DIR/TASK/NAME (with --keep)")
    _backend_args(s, "the fits", "the driver writes the records, the same either way")
    _bootstrap_args(s)
    _progress_arg(s)
    s.set_defaults(fn=_cmd_run_plan)

    s = sub.add_parser("evaluate", help="fit a model on a task, score it on the test split, write a record")
    _task_arg(s)
    s.add_argument("--model", help="module:Class, e.g. baselines.geometric:HomographyCV")
    s.add_argument("--checkpoint", help="a directory from 'oostraj train': load the model instead of fitting it")
    s.add_argument("--config", help="model config (TOML or JSON): keyword arguments of the class")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--seeds", help="several seeds, e.g. 0,1,2: one record each; the board shows mean and spread")
    s.add_argument("--name", help="display name on the board (default: the class name)")
    s.add_argument("--results", action=StoreOnce, default="runs/results", help="directory of result records")
    _data_arg(s)
    s.add_argument("--workers", type=int, default=1, help="generation workers if the data is not cached")
    _bootstrap_args(s)
    _progress_arg(s)
    s.set_defaults(fn=_cmd_evaluate)

    for cmd, text in (("reference", "score the true-camera reference (true camera + tuned smoother, motion model per "
                                    "agent type from the training split; a reference, not a bound), not a submission"),
                      ("oracle", "the former name of 'reference' (the same command)")):
        s = sub.add_parser(cmd, help=text)
        _scoring_args(s)
        s.set_defaults(fn=_cmd_reference)

    s = sub.add_parser("export-inputs", help="write a split's model inputs (no truth; train/val "
                           "with --with-truth) for a predictions-file submission")
    _task_arg(s)
    s.add_argument("--split", choices=("train", "val", "test"), default="test")
    s.add_argument("--with-truth", action="store_true",
                   help="train or val only: also write the windows' truth (truth_* arrays), to train outside the harness")
    s.add_argument("--out", action=StoreOnce, required=True, help=".npz file to write")
    _data_arg(s)
    _progress_arg(s)
    s.set_defaults(fn=_cmd_export_inputs)

    s = sub.add_parser("score", help="score a predictions file (.npz or .parquet) for a task's test windows")
    _scoring_args(s)
    s.add_argument("--predictions", required=True)
    s.add_argument("--name", help="display name on the board (default: the file's stem)")
    s.set_defaults(fn=_cmd_score)

    s = sub.add_parser("migrate", help="give datasets written before identity v2 their new identity, and move "
                                       "their records (same data, no refit)")
    s.add_argument("dataset", nargs="+", help="dataset directories")
    s.add_argument("--results", action=StoreOnce, help="a directory of result records: rewrite those of these datasets' old identity")
    s.add_argument("--dry-run", action="store_true", help="say what would change, change nothing")
    s.set_defaults(fn=_cmd_migrate)

    s = sub.add_parser("info", help="print a dataset's statistics")
    s.add_argument("dataset", help="a dataset directory")
    s.add_argument("--json", action="store_true", help="as JSON")
    s.set_defaults(fn=_cmd_info)

    s = sub.add_parser("plot", help="draw a scene: bird's-eye view beside the image plane (PNG)")
    s.add_argument("dataset", help="a dataset directory")
    s.add_argument("--scene", help="scene id (default: the first test scene)")
    s.add_argument("--frame", type=int, help="frame of the image plane (default: the scene's middle)")
    s.add_argument("--out", action=StoreOnce, help="PNG path (.png only), or a directory (existing, or ending in /) to write "
                                 "NAME-SCENE.png into (default: NAME-SCENE.png here)")
    s.set_defaults(fn=_cmd_plot)

    s = sub.add_parser("leaderboard", help="render the board from result records")
    s.add_argument("--results", action=StoreOnce, default="runs/results", help="directory of result records (default: runs/results)")
    s.add_argument("--out", action=StoreOnce, help="write Markdown here, with per-horizon figures (PNG) beside it "
                                 "(default: stdout, unless --html is given)")
    s.add_argument("--html", help="write a static HTML page (sortable tables, figures) here")
    s.add_argument("--plan", action="append", help="a plan file whose tables (e.g. the paper's Tables 1-3) are "
                                                   "rendered too (repeat for several)")
    s.set_defaults(fn=_cmd_leaderboard)
    _add_debug(p, sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``oostraj`` console script."""
    args = build_parser().parse_args(argv)
    try:
        _check_numbers(args)
        return int(args.fn(args))
    except OostrajError as exc:
        if getattr(args, "debug", False):
            import traceback

            traceback.print_exception(exc, file=sys.stderr)
        print(f"oostraj: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("oostraj: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (``oostraj leaderboard | head``): no traceback, and none at exit either
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
