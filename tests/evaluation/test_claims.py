"""Two run-plans on one results directory, and a run-plan killed mid-fit (issue 22): every entry
is fitted once, by one process, and every record is complete."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from oostraj_bench.evaluation.claims import CLAIMS_DIR
from oostraj_bench.evaluation.results import read_record

TESTS = Path(__file__).resolve().parents[1]


def _plan(tmp_path: Path, fit_s: float) -> Path:
    plan = tmp_path / "plan.toml"
    plan.write_text(f'tasks = ["tiny-test"]\nseeds = [0, 1]\n[[model]]\nname = "Slow"\n'
                    f'model = "models_for_tests:Slow"\nconfig = {{ fit_s = {fit_s} }}\n')
    return plan


def _run_plan(plan: Path, results: Path, data: Path, **env_vars: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]), **env_vars}
    return subprocess.Popen([sys.executable, "-m", "oostraj_bench.cli", "run-plan", str(plan), "--results",
                             str(results), "--data", f"tiny-test={data}", "--n-boot", "20", "--no-progress"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_claims(results: Path, n: int, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + 120
    while len(list((results / CLAIMS_DIR).glob("*.claim"))) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no claim appeared"
        time.sleep(0.05)


def _records(results: Path) -> list[Path]:
    recs = sorted(results.glob("*.json"))
    for r in recs:
        read_record(r)   # complete and valid
        json.loads(r.read_text())
    return recs


def test_two_run_plans_fit_each_entry_once(tmp_path: Path, tiny_dataset: Path) -> None:
    plan, results = _plan(tmp_path, 4.0), tmp_path / "res"
    first = _run_plan(plan, results, tiny_dataset)
    _wait_for_claims(results, 2, first)
    second = _run_plan(plan, results, tiny_dataset)
    out2, err2 = second.communicate(timeout=300)
    out1, err1 = first.communicate(timeout=300)
    assert first.returncode == 0 and second.returncode == 0, (err1, err2)
    assert "0 evaluations run" in out2 and "2 entries skipped: another run-plan (pid" in out2, out2
    assert "2 evaluations run" in out1
    assert len(_records(results)) == 2
    assert not list((results / CLAIMS_DIR).glob("*.claim")), "claims are released"


def test_a_killed_run_plan_resumes_without_duplicates(tmp_path: Path, tiny_dataset: Path) -> None:
    plan, results = _plan(tmp_path, 30.0), tmp_path / "res"
    first = _run_plan(plan, results, tiny_dataset)
    _wait_for_claims(results, 2, first)
    first.send_signal(signal.SIGKILL)
    first.communicate(timeout=60)
    assert not list(results.glob("*.json"))
    again = _run_plan(plan, results, tiny_dataset, SLOW_FIT_S="0")   # the same entries, quicker
    out, err = again.communicate(timeout=300)
    assert again.returncode == 0, err
    assert "2 evaluations run" in out and "skipped" not in out, out
    assert len(_records(results)) == 2


def test_a_stopped_run_plan_releases_its_claims(tmp_path: Path, tiny_dataset: Path) -> None:
    """SIGTERM (what ``kill`` and a scheduler send) unwinds run-plan: no claim is left behind."""
    plan, results = _plan(tmp_path, 30.0), tmp_path / "res"
    proc = _run_plan(plan, results, tiny_dataset)
    _wait_for_claims(results, 2, proc)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM
    assert not list(results.glob(f"{CLAIMS_DIR}/*.claim")) and not list(results.glob("*.json"))

