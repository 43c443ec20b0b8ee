"""Check (or publish) the identity of every registered synthetic task: ``identities.json``.

The manifest holds, per registered task, the ``content_hash`` its ``oostraj generate`` gives and,
for the minis, the digest of its first test scene's bytes (``first_test_scene``, which the test
suite checks on every run: ``tests/data/test_task_contract.py``). This script regenerates whole
tasks through the command line and compares their content hashes, so that a drift shows the day
it happens, on any machine::

    python benchmarks/check_identities.py                    # every synthetic task (hours)
    python benchmarks/check_identities.py --minis            # the minis only (minutes)
    python benchmarks/check_identities.py synth-urban-ego-v2 --workers 2
    python benchmarks/check_identities.py --minis --update   # write what was generated into the manifest

Datasets go to ``--work DIR/TASK`` (default ``runs/identities``); a task whose dataset is already
there is read, not generated again, unless ``--fresh`` (so a stopped run resumes). One line per
task: its published and its generated identity; exit status 1 if any differ (``--update``
rewrites those entries instead, and the first-test-scene digests of the minis). Real-data tasks
(Vi-Fi, JRDB) are listed with no identity: theirs depends on the user's copy of the files.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = ROOT / "identities.json"


def load_manifest(path: Path = MANIFEST) -> dict:
    """The manifest's contents (``{"tasks": {...}}``; empty where the file is missing)."""
    return json.loads(path.read_text()) if path.is_file() else {"tasks": {}}


def write_manifest(manifest: dict, path: Path = MANIFEST) -> None:
    """Write the manifest atomically, keys sorted."""
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)


def generated_identity(task: str, out: Path, workers: int, fresh: bool) -> str:
    """The content hash of ``task`` generated into ``out`` by the CLI (read where already there)."""
    meta = out / "dataset.json"
    if meta.is_file() and not fresh:
        return json.loads(meta.read_text())["content_hash"]
    cmd = [sys.executable, "-m", "oostraj_bench.cli", "generate", task, "--out", str(out), "--workers", str(workers)]
    if out.exists():
        cmd.append("--overwrite")
    subprocess.run(cmd, check=True, cwd=ROOT)
    return json.loads(meta.read_text())["content_hash"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("tasks", nargs="*", help="registered tasks (default: every synthetic task)")
    ap.add_argument("--minis", action="store_true", help="the minis only")
    ap.add_argument("--work", type=Path, default=ROOT / "runs" / "identities")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--fresh", action="store_true", help="generate again a task already in --work")
    ap.add_argument("--update", action="store_true", help="write the generated identities into the manifest")
    args = ap.parse_args(argv)

    from oostraj_bench.data.tasks import read_task_config
    from oostraj_bench.evaluation.catalogue import default_registry
    from oostraj_bench.generators.digests import first_test_scene_digest, metadata_digest

    reg = default_registry()
    synthetic = [t for t in reg.registration_order() if reg.get(t).producer]
    tasks = args.tasks or [t for t in synthetic if t.endswith("-mini") or not args.minis]
    unknown = [t for t in tasks if t not in synthetic]
    if unknown:
        print(f"check_identities: {unknown[0]}: not a registered synthetic task", file=sys.stderr)
        return 2
    manifest = load_manifest()
    entries = manifest.setdefault("tasks", {})
    for t in reg.registration_order():
        if not reg.get(t).producer:
            entries[t] = {"content_hash": None, "note": "real data: the identity depends on the user's files"}
    moved = 0
    print(f"{'task':34s} {'published':14s} {'generated':14s} {'seconds':>8s}")
    for task in tasks:
        start = time.perf_counter()
        here = generated_identity(task, args.work / task, args.workers, args.fresh)
        entry = entries.setdefault(task, {})
        published = entry.get("content_hash")
        state = "same" if published == here else ("new" if published is None else "MOVED")
        print(f"{task:34s} {str(published)[:12]:14s} {here[:12]:14s} {time.perf_counter() - start:8.0f}  {state}",
              flush=True)
        if args.update:
            entry["content_hash"] = here
            entry["metadata"] = metadata_digest(read_task_config(reg.get(task)))
            if task.endswith("-mini"):
                entry["first_test_scene"] = first_test_scene_digest(read_task_config(reg.get(task)))
            write_manifest(manifest)
        elif state != "same":
            moved += 1
    if moved:
        print(f"check_identities: {moved} task(s) gave another identity than identities.json", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
