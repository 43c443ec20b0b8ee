"""``oostraj verify``: score a published record again and compare.

A record says what a model scored; :func:`verify_record` makes the model score it again on the
record's own data and compares the two records figure by figure. How it is re-run, in this order:

1. the true-camera reference (``reference`` records): :func:`~oostraj_bench.evaluation.harness.evaluate_reference`;
2. a predictions-file record: the file it scored (``config.file``), looked up in the predictions
   directory, scored again;
3. a model whose checkpoint is there (``--checkpoints DIR``: ``DIR/TASK/NAME``, as ``run-plan
   --keep`` keeps them, of the record's model, config, seed and data): loaded, not fitted; the
   checkpoint's digest must be the one the record holds;
4. else the model refitted with the record's model, config, seed, control and torch threads.

Compared: every number of the two scores (headline metrics and their intervals, strata,
per-scene totals, curves, the SUM's distribution), as a relative difference; the example boxes
the record keeps, in pixels; the digest of the predictions, where the record holds one. A record
edited after the fact, even consistently (every figure scaled alike), differs from its re-run.

Pure comparison (:func:`compare_records`) is separate from running (:func:`rerun`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any

from oostraj_bench.evaluation.controls import CONTROL_SUFFIX
from oostraj_bench.evaluation.results import ResultRecord
from oostraj_bench.infra.errors import DataError, OostrajError, TaskError

#: The relative difference a figure may show by default, measured (session 26): the published
#: records of synth-urban-static-fixed-v3, made on another machine of this kind with the same
#: pinned stack, scored again here: the floors and the reference within 1.4e-13, the bootstrap
#: bounds of SensorConstant and HomographyCV within 5.2e-7, OOSTraj from its checkpoint 1.8e-6,
#: CalibratedPinhole (a Levenberg-Marquardt pose per window, whose BLAS kernels differ between
#: CPUs) 1.7e-4. So 1e-3: every edit of a figure by more than 0.1% is caught.
DEFAULT_RTOL = 1e-3
#: The difference the kept example boxes may show by default, px: they are kept to 0.1 px, so one
#: rounding step (CalibratedPinhole above: 0.1 px).
DEFAULT_ATOL_PX = 0.15
#: ``--exact``: the tolerance for the same machine and stack, where the predictions' digests
#: must agree too (float sums in another order still move the last bits: 1e-12).
EXACT_RTOL, EXACT_ATOL_PX = 1e-12, 0.0
#: The resamples of the intervals where a record does not say (``run-plan``'s default).
DEFAULT_N_BOOT = 1000


@dataclasses.dataclass(frozen=True)
class Comparison:
    """How far a re-run record lies from the published one.

    Attributes:
        max_rel: the largest relative difference over every number of the two scores.
        worst: where it is (a dotted path into ``score``), or a missing/extra key.
        max_px: the largest difference of the kept example boxes, px (nan where none are kept).
        same_digest: whether the predictions' digests agree (None where the record has none).
        structure: a difference no tolerance covers (keys missing, window counts), or None.
    """

    max_rel: float
    worst: str
    max_px: float
    same_digest: bool | None
    structure: str | None = None

    def ok(self, rtol: float, atol_px: float, exact: bool = False) -> bool:
        """Within the tolerances and nothing structural; with ``exact``, the predictions' digests
        agreeing too where there are two (another machine's kernels move the predictions' last bits)."""
        px_ok = math.isnan(self.max_px) or self.max_px <= atol_px
        digest_ok = not exact or self.same_digest is not False
        return self.structure is None and self.max_rel <= rtol and px_ok and digest_ok


@dataclasses.dataclass(frozen=True)
class Verdict:
    """One record's verification: how it was re-run, the comparison, the seconds it took; or the
    one-line reason it could not be re-run (``error``)."""

    path: Path
    how: str
    comparison: Comparison | None
    seconds: float
    error: str | None = None

    def ok(self, rtol: float, atol_px: float, exact: bool = False) -> bool:
        return self.error is None and self.comparison is not None and self.comparison.ok(rtol, atol_px, exact)


def _leaves(obj: Any, prefix: str = "") -> dict[str, Any]:
    """The numbers of a JSON-like object by dotted path (lists by index)."""
    if isinstance(obj, dict):
        out: dict[str, Any] = {}
        for k in sorted(obj):
            out.update(_leaves(obj[k], f"{prefix}.{k}" if prefix else str(k)))
        return out
    if isinstance(obj, (list, tuple)):
        out = {}
        for i, v in enumerate(obj):
            out.update(_leaves(v, f"{prefix}[{i}]"))
        return out
    return {prefix: obj}


def _rel(a: Any, b: Any) -> float:
    """Relative difference of two leaves: 0 where equal (NaN equals NaN), inf where not numbers alike."""
    if isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, (int, float)) or not isinstance(b, (int, float)):
        return 0.0 if a == b else math.inf
    if math.isnan(a) or math.isnan(b):
        return 0.0 if math.isnan(a) and math.isnan(b) else math.inf
    if a == b:
        return 0.0
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def _examples_px(a: Any, b: Any) -> float:
    """Largest difference (px) between two records' example payloads; nan where either has none."""
    if not a or not b:
        return math.nan
    la, lb = _leaves(a), _leaves(b)
    if la.keys() != lb.keys():
        return math.inf
    diffs = [abs(x - y) for k, x in la.items() for y in (lb[k],)
             if isinstance(x, (int, float)) and isinstance(y, (int, float)) and not isinstance(x, bool)
             and math.isfinite(x) and math.isfinite(y)]
    return max(diffs, default=0.0)


def compare_records(published: ResultRecord, again: ResultRecord) -> Comparison:
    """How far ``again`` (a re-run) lies from ``published``: every number of their scores, their
    example boxes and their predictions' digests (a pure function of the two records)."""
    structure = None
    if published.score.n_windows != again.score.n_windows:
        structure = f"{published.score.n_windows} test windows published, {again.score.n_windows} scored again"
    pa, pb = _leaves(published.score.as_dict()), _leaves(again.score.as_dict())
    missing = sorted(set(pa) ^ set(pb))
    if missing and structure is None:
        side = "published only" if missing[0] in pa else "re-run only"
        structure = f"score.{missing[0]}: {side}"
    worst, max_rel = "", 0.0
    for k in sorted(set(pa) & set(pb)):
        r = _rel(pa[k], pb[k])
        if r > max_rel:
            worst, max_rel = k, r
    da = (published.extra.get("digests") or {}).get("predictions")
    db = (again.extra.get("digests") or {}).get("predictions")
    same = None if da is None or db is None else da == db
    return Comparison(max_rel, worst, _examples_px(published.extra.get("examples"), again.extra.get("examples")),
                      same, structure)


def n_boot_of(rec: ResultRecord) -> int:
    """The resamples behind ``rec``'s intervals (``extra.n_boot``; older records: run-plan's default)."""
    return int(rec.extra.get("n_boot", DEFAULT_N_BOOT))


def _base_name(rec: ResultRecord) -> tuple[str, str | None]:
    control = (rec.extra.get("control") or {}).get("name")
    if control is None:
        return rec.name, None
    suffix = CONTROL_SUFFIX[control]
    return (rec.name[:-len(suffix)] if rec.name.endswith(suffix) else rec.name), control


def find_checkpoint(rec: ResultRecord, checkpoints: str | Path | None) -> Path | None:
    """The checkpoint of ``rec``'s very model in ``checkpoints`` (``DIR/TASK/NAME``: its model,
    config, seed and data), or None."""
    from oostraj_bench.evaluation.run_plan import checkpoint_dir, has_checkpoint

    if checkpoints is None:
        return None
    ck = checkpoint_dir(checkpoints, rec.task, _base_name(rec)[0])
    return ck if has_checkpoint(ck, rec.task_hash, rec.model, dict(rec.config), rec.seed) else None


def rerun(task: Any, rec: ResultRecord, path: Path, checkpoints: str | Path | None = None,
          predictions: str | Path | None = None, bundle: Path | None = None) -> tuple[ResultRecord, str]:
    """Score ``rec`` (read from ``path``) again on ``task`` (its data, checked by the caller); return
    the new record and how it was made (``reference``, ``predictions``, ``checkpoint``, ``refit``).
    A record of a submission ``bundle`` is scored from the bundle's checkpoint of its seed, or
    its predictions file (:mod:`~oostraj_bench.evaluation.bundle`).

    Raises:
        OostrajError: one line, where it cannot be re-run: the model does not import, the
            predictions file or the checkpoint it names is gone, its checkpoint's bytes differ.
    """
    from oostraj_bench.evaluation.digests import checkpoint_digest
    from oostraj_bench.evaluation.harness import evaluate, evaluate_reference, score_predictions
    from oostraj_bench.evaluation.reference import REFERENCE_MODEL
    from oostraj_bench.evaluation.threads import torch_threads

    n_boot, boot = n_boot_of(rec), rec.bootstrap_seed
    if rec.reference and rec.model == REFERENCE_MODEL:
        return evaluate_reference(task, seed=rec.seed, n_boot=n_boot, bootstrap_seed=boot), "reference"
    if bundle is not None:
        predictions = bundle / "predictions"
    if rec.model == "predictions-file":
        file = Path(predictions if predictions is not None else path.parent) / str(rec.config.get("file", ""))
        if not file.is_file():
            raise DataError(f"{path.name}: its predictions file {file} is gone")
        again = score_predictions(task, file, name=rec.name, seed=rec.seed, n_boot=n_boot, bootstrap_seed=boot)
        return again, "predictions"
    name, control = _base_name(rec)
    published_ck = (rec.extra.get("digests") or {}).get("checkpoint")
    if bundle is not None:
        ck = bundle / "checkpoints" / f"seed{rec.seed}"
        if not ck.is_dir():
            if published_ck is not None:
                raise DataError(f"{path.name}: its checkpoint is gone (no {ck})")
            ck = None
    else:
        ck = find_checkpoint(rec, checkpoints)
    if ck is None and published_ck is not None and checkpoints is not None and rec.seed == 0:
        raise DataError(f"{path.name}: its checkpoint is gone (no checkpoint of {rec.model} seed {rec.seed} on "
                        f"data {rec.task_hash[:12]} in {Path(checkpoints) / rec.task})")
    threads = int(rec.extra.get("torch_threads", 1))
    with torch_threads(threads, import_torch=False):
        if ck is not None:
            digest = checkpoint_digest(ck)
            if published_ck is not None and digest != published_ck:
                raise DataError(f"{path.name}: the checkpoint {ck} is not the one the record scored (digest "
                                f"{digest[7:19]}, the record's {published_ck[7:19]})")
            again = evaluate(task, None, checkpoint=ck, name=name, n_boot=n_boot, bootstrap_seed=boot, control=control)
            how = "checkpoint"
        else:
            again = evaluate(task, rec.model, dict(rec.config), seed=rec.seed, name=name, n_boot=n_boot,
                             bootstrap_seed=boot, control=control)
            how = "refit"
    return again, how


def verify_record(task: Any, rec: ResultRecord, path: Path, checkpoints: str | Path | None = None,
                  predictions: str | Path | None = None, bundle: Path | None = None) -> Verdict:
    """Re-run ``rec`` on ``task`` (:func:`rerun`) and compare (:func:`compare_records`); a record
    that cannot be re-run gives a :class:`Verdict` with its one-line ``error``."""
    t0 = time.perf_counter()
    if task.dataset.meta.content_hash != rec.task_hash:
        return Verdict(path, "-", None, 0.0, f"{path.name}: the data given for {rec.task} is "
                       f"{task.dataset.meta.content_hash[:12]}, the record's {rec.task_hash[:12]}")
    try:
        again, how = rerun(task, rec, path, checkpoints, predictions, bundle)
    except (OostrajError, TaskError) as exc:
        return Verdict(path, "-", None, time.perf_counter() - t0, str(exc).splitlines()[0])
    return Verdict(path, how, compare_records(rec, again), time.perf_counter() - t0)


def format_verdicts(verdicts: list[Verdict], rtol: float, atol_px: float, exact: bool = False) -> str:
    """The table ``oostraj verify`` prints: one row per record (its file name, how it was re-run,
    the largest relative difference of a figure, of an example box in px, whether the
    predictions' digests agree, the seconds, the verdict and, on a mismatch, where)."""
    width = max([len(v.path.name) for v in verdicts] + [6])
    head = f"{'record':<{width}} {'how':<11} {'max rel':>9} {'max px':>8} {'digest':>7} {'s':>7}  verdict"
    lines = [head, "-" * len(head)]
    for v in verdicts:
        c = v.comparison
        if c is None:
            lines.append(f"{v.path.name:<{width}} {v.how:<11} {'':>9} {'':>8} {'':>7} {v.seconds:7.1f}  error: {v.error}")
            continue
        digest = "-" if c.same_digest is None else ("same" if c.same_digest else "differs")
        px = "n/a" if math.isnan(c.max_px) else f"{c.max_px:.3g}"
        where = (c.structure or (f"score.{c.worst}" if c.max_rel > rtol else
                                 "the predictions' digest" if exact and c.same_digest is False else "the example boxes"))
        verdict = "ok" if v.ok(rtol, atol_px, exact) else f"MISMATCH ({where})"
        lines.append(f"{v.path.name:<{width}} {v.how:<11} {c.max_rel:9.2g} {px:>8} {digest:>7} {v.seconds:7.1f}  {verdict}")
    return "\n".join(lines)


def summary_exit(verdicts: list[Verdict], rtol: float, atol_px: float, exact: bool = False) -> int:
    """0 where every record verified, 2 where one could not be re-run, else 1 (a mismatch)."""
    if any(v.error for v in verdicts):
        return 2
    return 0 if all(v.ok(rtol, atol_px, exact) for v in verdicts) else 1


def bundle_of(path: Path) -> Path | None:
    """The submission bundle a record file lies in (``BUNDLE/records/FILE``), or None."""
    from oostraj_bench.evaluation.bundle import is_bundle

    root = path.parent.parent
    return root if path.parent.name == "records" and is_bundle(root) else None


def record_paths(items: list[str]) -> list[Path]:
    """The record files that ``items`` name (files, directories of records, or submission
    bundles: their ``records/``), sorted, unique."""
    from oostraj_bench.evaluation.bundle import is_bundle

    out: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir() and is_bundle(p):
            out.extend(sorted((p / "records").glob("*.json")))
        elif p.is_dir():
            out.extend(sorted(p.glob("*.json")))
        elif p.is_file():
            out.append(p)
        else:
            raise DataError(f"{p}: no such record file or directory")
    return sorted(dict.fromkeys(out))



def is_held_out(task: Any) -> bool:
    """Whether ``task``'s data is a held-out twin (test scenes from a maintainer's secret seed)."""
    return bool((task.dataset.meta.extra or {}).get("held_out_test"))


def score_held_out(task: Any, rec: ResultRecord, path: Path, checkpoints: str | Path | None = None,
                   bundle: Path | None = None) -> ResultRecord:
    """``rec``'s model scored on ``task``, the held-out twin of the record's data: from its
    checkpoint (the bundle's, or a kept one) where there is one, else refitted on the twin's
    training split (the public one); the true-camera reference alike. The record returned is
    marked held-out (``extra.held_out``: the public record's file name, data and SUM), named as
    the public one.

    Raises:
        OostrajError: a predictions file (it covers the public test windows only), or a model
            that cannot be re-run.
    """
    from oostraj_bench.evaluation.harness import evaluate, evaluate_reference
    from oostraj_bench.evaluation.reference import REFERENCE_MODEL
    from oostraj_bench.evaluation.threads import torch_threads

    if rec.model == "predictions-file":
        raise DataError(f"{path.name}: a predictions file covers the public test windows only: submit a model "
                        "or a checkpoint to be scored on the held-out scenes")
    n_boot, boot = n_boot_of(rec), rec.bootstrap_seed
    if rec.reference and rec.model == REFERENCE_MODEL:
        again = evaluate_reference(task, seed=rec.seed, n_boot=n_boot, bootstrap_seed=boot)
    else:
        name, control = _base_name(rec)
        ck = (bundle / "checkpoints" / f"seed{rec.seed}") if bundle is not None else find_checkpoint(rec, checkpoints)
        ck = ck if ck is not None and ck.is_dir() else None
        with torch_threads(int(rec.extra.get("torch_threads", 1)), import_torch=False):
            if ck is not None:
                again = evaluate(task, None, checkpoint=ck, name=name, n_boot=n_boot, bootstrap_seed=boot,
                                 control=control, public_hash=rec.task_hash)
            else:
                again = evaluate(task, rec.model, dict(rec.config), seed=rec.seed, name=name, n_boot=n_boot,
                                 bootstrap_seed=boot, control=control)
    again = dataclasses.replace(again, name=rec.name)
    again.extra["examples"] = []   # the held-out test truth stays with the maintainers (the seed is reused)
    again.extra["held_out"] = {"public_record": path.name, "public_hash": rec.task_hash,
                               "public_sum": rec.score.mean("sum"), "how": "checkpoint" if "from_checkpoint"
                               in again.timing else ("reference" if rec.reference else "refit")}
    return again
