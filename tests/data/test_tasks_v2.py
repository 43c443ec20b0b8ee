"""The v2 task registry (issue 11): v2 configs switch on the integrity rules, v1 tasks are
deprecated but generate exactly as before, and the held-out test seed is read and kept apart."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from oostraj_bench.generators.stored_config import normalize_config
from oostraj_bench.generators.task_config import parse_config
from oostraj_bench.infra.errors import ConfigError
from oostraj_bench.data.storage import read_dataset
from oostraj_bench.data.samples import window_spec
from oostraj_bench.data.tasks import cache_path, held_out_test_seed, read_task_config
from oostraj_bench.evaluation.catalogue import V1_DEPRECATED, default_registry

V2 = ("synth-urban-static-v2", "synth-urban-masked-v2", "synth-urban-static-calib-v2")
V1 = ("synth-urban-static-v1", "synth-urban-static-mini", "synth-urban-masked-v1", "synth-urban-masked-mini",
      "synth-urban-ego-v1", "synth-urban-ego-mini", "synth-highway-ego-v1", "synth-highway-ego-mini")

#: The tiny fixture's hashes as the code before issue 11 wrote them (a v1-shaped config).
TINY_DATA_HASH = "95a2f1ac8252b8edb52774e5a364e5ecba28af6b3cefff31d17be60ca56176cb"
TINY_CONTENT_HASH = "aa5e636c80df454cabb6748be0e6c2e5ae043c2a189d0d5a39872742a51eea21"


def test_v1_tasks_are_deprecated_with_the_reason_and_shown_so(capsys) -> None:
    from oostraj_bench.cli import main

    reg = default_registry()
    for tid in V1:
        assert "v1: test windows overlap" in reg.get(tid).deprecated, tid
    assert "test cameras may equal training cameras" in reg.get("synth-urban-static-v1").deprecated
    assert reg.get("synth-urban-static-v1").deprecated == V1_DEPRECATED
    for tid in V2 + tuple(f"{t}-mini" for t in V2):   # v2: deprecated by issue 24, with its reasons
        assert reg.get(tid).deprecated.startswith("v2: one map shared by train and test"), tid
    for tid in tuple(t.replace("-v2", "-v3") for t in V2) + ("vifi-paper", "jrdb-clean"):
        assert reg.get(tid).deprecated == "", tid
    assert main(["tasks"]) == 0
    lines = {ln.split()[0]: ln for ln in capsys.readouterr().out.splitlines()}
    for tid in V1:
        assert lines[tid].endswith(f"(deprecated: {reg.get(tid).deprecated})"), tid
    for tid in V2:
        v3 = tid.replace("-v2", "-v3")
        assert "deprecated" in lines[tid] and "deprecated" not in lines[v3] and f"{v3}-mini" in lines, tid


@pytest.mark.parametrize("tid", V2 + tuple(f"{t}-mini" for t in V2))
def test_v2_configs_switch_the_integrity_rules_on(tid: str) -> None:
    config = read_task_config(default_registry().get(tid))
    cfg = parse_config(config)
    spec = window_spec(config)
    assert config["task"]["name"] == tid
    assert spec.leak_free and cfg.task.world_transform and cfg.task.world_shift_m >= 100
    assert cfg.camera.placement == "continuous"
    assert (cfg.camera.min_separation_m, cfg.camera.min_separation_deg) == (10.0, 20.0)
    assert spec.protocol == ("masked" if "masked" in tid else "out-of-sight")
    if "calib" in tid:
        assert spec.calib_history_s == 30.0
        window_s = (spec.t_obs + spec.t_pred) * cfg.step_s
        assert cfg.sumo.duration_s >= spec.calib_history_s + window_s + 10, "room for windows after 30 s"
    else:
        assert spec.calib_history_s == 0.0
    stored = normalize_config(config)
    assert stored["windows"]["leak_free"] is True and stored["camera"]["placement"] == "continuous", \
        "a v2 config is stored in full"


def test_static_and_calib_v2_share_their_scenes() -> None:
    reg = default_registry()
    for suffix in ("", "-mini"):
        a, b = (read_task_config(reg.get(f"synth-urban-{t}-v2{suffix}")) for t in ("static", "static-calib"))
        for table in ("sumo", "camera", "noise", "visibility"):
            assert a[table] == b[table], table
        assert {k: v for k, v in a["task"].items() if k not in ("name", "description")} == \
            {k: v for k, v in b["task"].items() if k not in ("name", "description")}


def test_v1_configs_generate_and_are_stored_exactly_as_before(tiny_dataset: Path) -> None:
    ds = read_dataset(tiny_dataset)
    assert ds.meta.data_hash == TINY_DATA_HASH, "the bytes of a v1-shaped task did not change"
    assert ds.meta.content_hash == TINY_CONTENT_HASH, "nor its identity (no new key in its stored config)"
    assert set(ds.meta.extra) == {"image_size"}
    for tid in V1[:4]:
        stored = normalize_config(read_task_config(default_registry().get(tid)))
        assert "placement" not in stored["camera"] and "world_transform" not in stored["task"], tid
        assert "leak_free" not in stored["windows"] and "calib_history_s" not in stored["windows"], tid


def test_the_held_out_seed_is_read_from_the_environment_or_a_file(tmp_path: Path) -> None:
    assert held_out_test_seed({}) is None
    assert held_out_test_seed({"OOSTRAJ_TEST_SEED": " 123456789012345678901234567890 "}) == 123456789012345678901234567890
    f = tmp_path / "seed"
    f.write_text("42\n")
    assert held_out_test_seed({"OOSTRAJ_TEST_SEED_FILE": str(f)}) == 42
    for env, match in [({"OOSTRAJ_TEST_SEED": "-3"}, "OOSTRAJ_TEST_SEED: expected a decimal integer"),
                       ({"OOSTRAJ_TEST_SEED": "0x2a"}, "OOSTRAJ_TEST_SEED: expected a decimal integer"),
                       ({"OOSTRAJ_TEST_SEED": "1", "OOSTRAJ_TEST_SEED_FILE": str(f)}, "set only one"),
                       ({"OOSTRAJ_TEST_SEED_FILE": str(tmp_path / "missing")}, "cannot read"),
                       ({"OOSTRAJ_TEST_SEED_FILE": str(Path(__file__))}, "inside the repository")]:
        with pytest.raises(ConfigError, match=match) as exc:
            held_out_test_seed(env)
        assert "\n" not in str(exc.value) and "0x2a" not in str(exc.value)


def test_a_held_out_seed_gets_a_cache_entry_of_its_own(monkeypatch: pytest.MonkeyPatch) -> None:
    config = read_task_config(default_registry().get("synth-urban-static-v2-mini"))
    monkeypatch.delenv("OOSTRAJ_TEST_SEED", raising=False)
    monkeypatch.delenv("OOSTRAJ_TEST_SEED_FILE", raising=False)
    public = cache_path("synth-urban-static-v2-mini", config)
    monkeypatch.setenv("OOSTRAJ_TEST_SEED", "8734519283117")
    held = cache_path("synth-urban-static-v2-mini", config)
    assert held != public and held.parent == public.parent and "8734519283117" not in str(held)


def test_a_held_out_seed_equal_to_the_public_seed_is_refused(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from oostraj_bench.generators.pipeline import generate

    config = read_task_config(default_registry().get("synth-urban-static-v2-mini"))
    monkeypatch.setenv("OOSTRAJ_TEST_SEED", str(config["task"]["seed"]))
    with pytest.raises(ConfigError, match="equals the task's public seed"):
        generate(config, tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()


def test_info_prints_how_far_test_cameras_stand_from_training_ones(tiny_dataset: Path, capsys) -> None:
    from oostraj_bench.cli import main

    assert main(["info", str(tiny_dataset), "--json"]) == 0
    sep = json.loads(capsys.readouterr().out)["camera_separation"]
    assert sep["frame"] == "stored world frame" and sep["distance_m"] >= 0 and 0 <= sep["yaw_deg"] <= 180
    assert main(["info", str(tiny_dataset)]) == 0
    assert "closest val/test camera to a training camera" in capsys.readouterr().out
