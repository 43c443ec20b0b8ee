"""Generation at scale: resuming a killed run, a failing scene, and the Ray backend (on loopback)."""

from __future__ import annotations

import copy
import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import oostraj_bench.generators.work_files as work_files
from oostraj_bench.generators.pipeline import generate
from oostraj_bench.generators.work_files import work_dir
from oostraj_bench.infra.errors import ConfigError, GenerationError

FILES = ("agents.parquet", "tracks.parquet", "cameras.parquet", "dataset.json")


def test_a_failed_run_keeps_its_scenes_and_resumes(tiny_config: dict, tiny_dataset: Path, tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "data"
    real = work_files.run_scene
    calls: list[int] = []

    def flaky(cfg, index):
        calls.append(index)
        if index == 2:
            raise GenerationError("scene s0002 (seed 1): sumo failed (seed 1): simulated crash")
        return real(cfg, index)

    monkeypatch.setattr(work_files, "run_scene", flaky)
    with pytest.raises(GenerationError, match="scene s0002"):
        generate(copy.deepcopy(tiny_config), out, progress=False)
    assert not out.exists(), "no partial dataset"
    work = work_dir(out)
    assert sorted(p.name for p in work.glob("*.json")) == ["config.json", "s0000.json", "s0001.json"]
    monkeypatch.setattr(work_files, "run_scene", lambda cfg, index: (calls.append(index), real(cfg, index))[1])
    calls.clear()
    generate(copy.deepcopy(tiny_config), out, progress=False)
    assert calls == [2], "only the missing scene runs again"
    assert not work.exists()
    for f in FILES:
        assert (out / f).read_bytes() == (tiny_dataset / f).read_bytes(), f


def test_a_work_directory_of_another_config_is_refused(tiny_config: dict, tmp_path: Path) -> None:
    out = tmp_path / "data"
    work_dir(out).mkdir(parents=True)
    (work_dir(out) / "config.json").write_text("{}")
    with pytest.raises(ConfigError, match="holds the scenes of another config"):
        generate(copy.deepcopy(tiny_config), out, progress=False)
    with pytest.raises(ConfigError, match="--backend"):
        generate(copy.deepcopy(tiny_config), tmp_path / "b", backend="spark", progress=False)


def _can_unshare() -> bool:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    return subprocess.run(["unshare", "-n", "true"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _can_unshare(), reason="needs unshare -n (root) to keep Ray on a loopback-only network")
def test_ray_backend_gives_the_same_bytes_on_loopback_only(tiny_config: dict, tiny_dataset: Path, tmp_path: Path) -> None:
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    script = textwrap.dedent(f"""
        import json, subprocess, sys
        from pathlib import Path
        from oostraj_bench.generators.pipeline import generate
        cfg = json.loads(Path({str(tmp_path / 'cfg.json')!r}).read_text())
        generate(cfg, Path({str(out)!r}), workers=2, progress=False, backend="ray")
        # Inside this network namespace the only interface is loopback: list what listened.
        print(subprocess.run(["ip", "-o", "addr"], capture_output=True, text=True).stdout)
    """)
    (tmp_path / "cfg.json").write_text(json.dumps(tiny_config))
    cmd = ["unshare", "-n", "sh", "-c", f"ip link set lo up && {sys.executable} -c \"$0\"", script]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=Path(__file__).resolve().parents[2])
    assert res.returncode == 0, res.stderr[-2000:]
    assert "lo " in res.stdout and "eth" not in res.stdout
    for f in FILES:
        assert (out / f).read_bytes() == (tiny_dataset / f).read_bytes(), f
