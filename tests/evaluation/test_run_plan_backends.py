"""Where a plan's fits run: in this process, in worker processes, on a local Ray, or on a Ray
cluster that is named (``$RAY_ADDRESS`` or ``--ray-address``). The records are the same
whichever, apart from timings, peak memory and dates; each fit has torch on a pinned thread
count, noted in the record; ``generate`` joins a named cluster too and writes the same bytes."""

from __future__ import annotations

import contextlib
import copy
import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from oostraj_bench.evaluation.plan import parse_plan
from oostraj_bench.evaluation.threads import torch_threads
from oostraj_bench.evaluation.run_plan import run_plan
from oostraj_bench.infra.errors import ConfigError
from oostraj_bench.infra.ray_session import ray_address

SMALL = dict(d_model=16, layers=1, heads=2, ff=32, token_stride=5, epochs=1, batch_size=16, progress=False)
PLAN = {"tasks": ["tiny-test"], "seeds": [0, 1], "model": [
    {"name": "Floor", "model": "baselines.constant:MeanBox", "seeds": [0]},
    {"name": "HomographyCV", "model": "baselines.geometric:HomographyCV", "seeds": [0]},
    {"name": "OOSTraj", "model": "baselines.learned:OOSTraj", "config": SMALL}]}
ROOT = Path(__file__).resolve().parents[2]


def _normalised(results: Path) -> dict[str, dict]:
    """Every record of ``results`` by file name, without what may differ between runs: timings,
    peak memory, the date (and the batch check's own wall time), and the digest of a checkpoint
    (only a fit that keeps one records it; the predictions' digest stays and must agree)."""
    out = {}
    for p in sorted(results.glob("*.json")):
        d = json.loads(p.read_text())
        for key in ("timing", "peak_rss_mb", "date"):
            d.pop(key)
        d["extra"].get("protocol", {}).pop("check_wall_s", None)
        d["extra"].get("digests", {}).pop("checkpoint", None)
        out[p.name] = d
    return out


@pytest.fixture(scope="module")
def here_records(tiny_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:
    """The plan's records fitted one after the other in this process."""
    res = tmp_path_factory.mktemp("here") / "res"
    assert run_plan(parse_plan(copy.deepcopy(PLAN)), res, {"tiny-test": str(tiny_dataset)}, progress=False,
                    n_boot=20, log=lambda *_: None) == 4
    return _normalised(res)


def test_records_note_the_pinned_torch_threads(here_records: dict[str, dict]) -> None:
    assert len(here_records) == 4
    assert {r["extra"]["torch_threads"] for r in here_records.values()} == {1}


def test_worker_processes_write_the_same_records(tiny_dataset: Path, tmp_path: Path, here_records) -> None:
    lines: list[str] = []
    n = run_plan(parse_plan(copy.deepcopy(PLAN)), tmp_path / "res", {"tiny-test": str(tiny_dataset)},
                 progress=False, n_boot=20, log=lines.append, workers=2)
    assert n == 4 and len(lines) == 4
    assert _normalised(tmp_path / "res") == here_records


def test_torch_threads_are_pinned_within_and_restored_after() -> None:
    import torch

    before = torch.get_num_threads()
    with torch_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before


def test_the_cluster_address_comes_from_the_flag_then_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    assert ray_address(None) is None
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:6390")
    assert ray_address(None) == "127.0.0.1:6390"
    assert ray_address("10.0.0.2:6379") == "10.0.0.2:6379"
    monkeypatch.setenv("RAY_ADDRESS", "  ")
    assert ray_address(None) is None


@pytest.mark.parametrize("kw, flag", [({"workers": 0}, "--workers"), ({"threads": 0}, "--threads"),
                                      ({"backend": "spark"}, "--backend")])
def test_bad_run_settings_are_refused(tiny_dataset: Path, tmp_path: Path, kw: dict, flag: str) -> None:
    with pytest.raises(ConfigError, match=flag):
        run_plan(parse_plan(copy.deepcopy(PLAN)), tmp_path / "res", {"tiny-test": str(tiny_dataset)},
                 progress=False, log=lambda *_: None, **kw)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray_cli() -> list[str]:
    return [str(Path(sys.executable).parent / "ray")]


@pytest.fixture(scope="module")
def head_node(tmp_path_factory: pytest.TempPathFactory):
    """A Ray head node on loopback, started as a user starts a cluster (``ray start --head``), with
    its own authentication token (Ray 2.61 turns token authentication on by default, and a head
    node needs its token before it starts: here a file of this test's, named by
    ``RAY_AUTH_TOKEN_PATH`` for the head and every driver, never ``~/.ray``). Started with
    ``--block`` in a process group of its own, which the teardown ends: ``ray stop`` would end
    every Ray on the machine, another test process's included."""
    pytest.importorskip("ray")
    port = _free_port()
    token = tmp_path_factory.mktemp("ray-auth") / "token"
    token.write_text(secrets.token_hex(32))
    mp = pytest.MonkeyPatch()
    mp.setenv("RAY_AUTH_TOKEN_PATH", str(token))
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    env.pop("RAY_ADDRESS", None)
    start = _ray_cli() + ["start", "--head", "--block", "--node-ip-address", "127.0.0.1", "--port", str(port),
                          "--num-cpus", "2", "--include-dashboard", "false", "--disable-usage-stats"]
    log = tmp_path_factory.mktemp("ray-head") / "head.log"
    with open(log, "w") as out:
        head = subprocess.Popen(start, stdout=out, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    address = f"127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 180
        while "Ray runtime started" not in log.read_text():      # what ray start prints once it is up
            assert head.poll() is None, log.read_text()[-2000:]
            assert time.monotonic() < deadline, "the Ray head did not start in 180 s"
            time.sleep(1)
        yield address
    finally:
        with contextlib.suppress(ProcessLookupError):   # as ray stop --force does, to this cluster alone
            os.killpg(head.pid, signal.SIGKILL)
        head.wait(timeout=60)
        mp.undo()


def _drivers(address: str) -> int:
    """How many drivers (jobs) the cluster at ``address`` has seen, this asking one included."""
    script = ("import ray; ray.init(address=%r, log_to_driver=False); "
              "from ray._private.state import state; print(len(state.job_table()))") % address
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    return int(res.stdout.strip().splitlines()[-1])


def _oostraj(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "oostraj_bench.cli", *args], capture_output=True, text=True,
                          env=env, timeout=600, cwd=ROOT)


def test_a_named_cluster_is_joined_by_run_plan_and_generate(head_node: str, tiny_config: dict, tiny_dataset: Path,
                                                            tmp_path: Path, here_records) -> None:
    (tmp_path / "plan.json").write_text(json.dumps(PLAN))
    plan_toml = tmp_path / "plan.toml"
    small = ", ".join(f"{k} = {json.dumps(v).lower() if isinstance(v, bool) else json.dumps(v)}" for k, v in SMALL.items())
    plan_toml.write_text('tasks = ["tiny-test"]\nseeds = [0, 1]\n'
                         '[[model]]\nname = "Floor"\nmodel = "baselines.constant:MeanBox"\nseeds = [0]\n'
                         '[[model]]\nname = "HomographyCV"\nmodel = "baselines.geometric:HomographyCV"\nseeds = [0]\n'
                         f'[[model]]\nname = "OOSTraj"\nmodel = "baselines.learned:OOSTraj"\nconfig = {{ {small} }}\n')
    before = _drivers(head_node)
    # $RAY_ADDRESS set, as on a cluster's login node: run-plan joins it (it used to fail in ray.init)
    env = {**os.environ, "RAY_ADDRESS": head_node, "OOSTRAJ_HOME": str(tmp_path / "home")}
    res = _oostraj("run-plan", str(plan_toml), "--results", str(tmp_path / "res"), "--data",
                   f"tiny-test={tiny_dataset}", "--n-boot", "20", "--backend", "ray", "--workers", "2",
                   "--no-progress", env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "4 evaluations run" in res.stdout
    assert _normalised(tmp_path / "res") == here_records
    # --ray-address, with $RAY_ADDRESS unset: generate joins it and writes the same bytes
    env.pop("RAY_ADDRESS")
    (tmp_path / "task.json").write_text(json.dumps(tiny_config))
    res = _oostraj("generate", "--config", str(tmp_path / "task.json"), "--out", str(tmp_path / "data"),
                   "--backend", "ray", "--ray-address", head_node, "--workers", "2", "--no-progress", env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    for name in ("agents.parquet", "tracks.parquet", "cameras.parquet", "dataset.json"):
        assert (tmp_path / "data" / name).read_bytes() == (tiny_dataset / name).read_bytes(), name
    assert _drivers(head_node) - before == 3   # run-plan and generate ran as its drivers (and the second probe)


def test_ray_address_needs_the_ray_backend(tiny_dataset: Path, tmp_path: Path) -> None:
    res = _oostraj("run-plan", str(ROOT / "baselines/configs/board_v2.toml"), "--results", str(tmp_path / "res"),
                   "--ray-address", "127.0.0.1:1", "--no-progress", env=dict(os.environ))
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == ["oostraj: error: --ray-address: only with --backend ray"]


# --- kept checkpoints: the board's model, published (issue 15 item 5) ------------------------------


def test_kept_checkpoints_score_exactly_their_records(tiny_dataset: Path, tmp_path: Path, here_records) -> None:
    """``--keep OOSTraj`` keeps the seed-0 model; ``evaluate --checkpoint`` on it gives that
    record's scores exactly; records that exist without a checkpoint are refitted (so record and
    checkpoint are one model), and a rerun with both in place fits nothing."""
    from oostraj_bench.evaluation.harness import evaluate
    from oostraj_bench.evaluation.task_data import load_task
    from oostraj_bench.evaluation.results import read_record
    from oostraj_bench.evaluation.run_plan import checkpoint_dir

    res, cks = tmp_path / "res", tmp_path / "ck"
    data = {"tiny-test": str(tiny_dataset)}
    plan = parse_plan(copy.deepcopy(PLAN))
    assert run_plan(plan, res, data, progress=False, n_boot=20, log=lambda *_: None) == 4
    # records in place, no checkpoint: only the kept entry's seed-0 fit runs again
    lines: list[str] = []
    assert run_plan(plan, res, data, progress=False, n_boot=20, log=lines.append, checkpoints=cks,
                    keep={"OOSTraj"}) == 1
    assert lines[0] == "tiny-test: 3 of 4 entries already have records"
    assert len(lines) == 2 and "OOSTraj seed 0" in lines[1]
    ck = checkpoint_dir(cks, "tiny-test", "OOSTraj")
    assert (ck / "checkpoint.json").is_file() and not checkpoint_dir(cks, "tiny-test", "Floor").exists()
    assert _normalised(res) == here_records                # the refit is the same model: the same record
    assert run_plan(plan, res, data, progress=False, n_boot=20, log=lambda *_: None, checkpoints=cks,
                    keep={"OOSTraj"}) == 0
    rec = read_record(next(res.glob("tiny-test__OOSTraj__*seed0.json")))
    again = evaluate(load_task("tiny-test", data=str(tiny_dataset), progress=False), None, checkpoint=ck,
                     name="OOSTraj", n_boot=20)
    assert again.score.as_dict() == rec.score.as_dict() and again.config == rec.config and again.seed == 0


@pytest.mark.parametrize("kw, match", [({"keep": {"OOSTraj"}}, "--keep NAMES and --checkpoints DIR go together"),
                                       ({"keep": {"Nope"}, "checkpoints": "ck"}, "--keep 'Nope': not a model")])
def test_bad_keep_settings_are_refused(tiny_dataset: Path, tmp_path: Path, kw: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        run_plan(parse_plan(copy.deepcopy(PLAN)), tmp_path / "res", {"tiny-test": str(tiny_dataset)},
                 progress=False, log=lambda *_: None, **kw)
    assert not (tmp_path / "res").exists()


def _ray_fit_workers() -> list[int]:
    """Pids of Ray workers running a fit now (Ray titles them ``ray::fit_job``)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if (d / "cmdline").read_bytes().startswith(b"ray::fit_job"):
                    pids.append(int(d.name))
            except OSError:
                continue
    return pids


def test_a_local_ray_writes_the_same_records_even_when_a_worker_is_killed(
        tiny_dataset: Path, tmp_path: Path, here_records, monkeypatch: pytest.MonkeyPatch) -> None:
    """A local Ray writes the records the fits in this process wrote; and (issue 22) a Ray worker
    killed mid-fit changes none of them: the plan finishes (Ray runs the fit again; fits are
    seeded)."""
    import signal
    import threading
    import time

    pytest.importorskip("ray")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    killed: list[int] = []
    stop = threading.Event()

    def kill_one() -> None:
        while not stop.is_set() and not killed:
            pids = _ray_fit_workers()
            if pids:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])
            time.sleep(0.02)

    killer = threading.Thread(target=kill_one, daemon=True)
    killer.start()
    try:
        n = run_plan(parse_plan(copy.deepcopy(PLAN)), tmp_path / "res", {"tiny-test": str(tiny_dataset)},
                     progress=False, n_boot=20, log=lambda *_: None, workers=2, backend="ray")
    finally:
        stop.set()
        killer.join(10)
    assert killed, "no Ray worker was seen fitting"
    assert n == 4
    assert _normalised(tmp_path / "res") == here_records
