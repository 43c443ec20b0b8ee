"""Tests of the SUMO grid generator (a real, short libsumo simulation)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.generators import sources, sumo_grid, sumo_scenario
from oostraj_bench.generators.sumo_grid import record, step_bare
from oostraj_bench.generators.recorded import RecordedTracks
from oostraj_bench.generators.sumo_scenario import ScenarioFiles, build_scenario, junction_positions, net_bounds
from oostraj_bench.generators.sumo_config import SumoGridConfig
from oostraj_bench.generators.workers import scene_temp_prefix
from oostraj_bench.infra.config import from_dict
from oostraj_bench.infra.errors import ConfigError, GenerationError

CFG = SumoGridConfig(duration_s=20.0, warmup_s=10.0)

ARRAYS = (
    "agent_id",
    "agent_type",
    "length",
    "width",
    "height",
    "row_agent",
    "row_frame",
    "x",
    "y",
    "heading",
    "junctions",
)


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> tuple[ScenarioFiles, RecordedTracks]:
    files = build_scenario(CFG, 1, tmp_path_factory.mktemp("seed1"))
    return files, record(files, CFG, 1)


@pytest.fixture(scope="module")
def other_seed(tmp_path_factory: pytest.TempPathFactory) -> RecordedTracks:
    files = build_scenario(CFG, 2, tmp_path_factory.mktemp("seed2"))
    return record(files, CFG, 2)


def _equal(a: RecordedTracks, b: RecordedTracks) -> bool:
    if a.n_frames != b.n_frames or a.sumo_version != b.sumo_version:
        return False
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ARRAYS)


def _consecutive(tr: RecordedTracks) -> np.ndarray:
    """(M-1,) bool: row i and row i+1 are the same agent in consecutive frames."""
    return (tr.row_agent[1:] == tr.row_agent[:-1]) & (tr.row_frame[1:] == tr.row_frame[:-1] + 1)


def test_schema(scene: tuple[ScenarioFiles, RecordedTracks]) -> None:
    files, tr = scene
    a = len(tr.agent_id)
    m = len(tr.x)
    assert a > 0 and m > 0
    assert tr.n_frames == 200
    assert tr.sumo_version.startswith("1.")
    assert len(set(tr.agent_id.tolist())) == a
    for k in ("agent_type", "length", "width", "height"):
        assert getattr(tr, k).shape == (a,)
    for k in ("row_agent", "row_frame", "x", "y", "heading"):
        assert getattr(tr, k).shape == (m,)
    assert tr.row_agent.dtype == np.int32 and tr.row_frame.dtype == np.int32
    for k in ("length", "width", "height", "x", "y", "heading"):
        assert getattr(tr, k).dtype == np.float64
    assert np.all((tr.row_agent >= 0) & (tr.row_agent < a))
    assert np.all((tr.row_frame >= 0) & (tr.row_frame < tr.n_frames))
    # Sorted by (agent, frame), no duplicates; agents numbered by first appearance.
    key = tr.row_agent.astype(np.int64) * tr.n_frames + tr.row_frame
    assert np.all(np.diff(key) > 0)
    first = np.full(a, tr.n_frames)
    np.minimum.at(first, tr.row_agent, tr.row_frame)
    assert np.all(np.diff(first) >= 0)
    assert np.all((tr.heading > -np.pi) & (tr.heading <= np.pi))
    assert np.all(tr.length > 0) and np.all(tr.width > 0) and np.all(tr.height > 0)
    for aid, kind in zip(tr.agent_id, tr.agent_type):
        assert (kind, aid[:4]) in {("pedestrian", "ped:"), ("vehicle", "veh:")}
    assert tr.junctions.shape == (CFG.grid_number**2, 2)
    assert np.array_equal(tr.junctions, junction_positions(files.net))


def test_both_types_present(scene: tuple[ScenarioFiles, RecordedTracks]) -> None:
    _, tr = scene
    kinds = tr.agent_type[tr.row_agent]
    for kind in ("pedestrian", "vehicle"):
        per_frame = np.bincount(tr.row_frame[kinds == kind], minlength=tr.n_frames)
        assert per_frame.min() > 0, kind
    assert set(tr.agent_type.tolist()) == {"pedestrian", "vehicle"}


def test_deterministic(scene: tuple[ScenarioFiles, RecordedTracks], tmp_path: Path) -> None:
    files, tr = scene
    assert _equal(tr, record(files, CFG, 1))
    # Regenerating the scenario from scratch with the same seed gives the same tracks.
    files2 = build_scenario(CFG, 1, tmp_path / "again")
    assert _equal(tr, record(files2, CFG, 1))


def test_the_source_records_in_a_swept_temporary(scene: tuple[ScenarioFiles, RecordedTracks],
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """The registry's SUMO source (:mod:`generators.sources`): the same tracks, built in a temporary
    directory named for the scene and this process (what a killed run leaves is swept), removed after."""
    _, tr = scene
    built: list[Path] = []

    def build(cfg: SumoGridConfig, seed: int, workdir: Path) -> ScenarioFiles:
        built.append(Path(workdir))
        return build_scenario(cfg, seed, workdir)

    monkeypatch.setattr(sumo_grid, "build_scenario", build)
    got = sources.SOURCES["sumo"].record(CFG, 1, "s0007")
    assert _equal(tr, got) and got.carrier == -1
    assert len(built) == 1 and built[0].name.startswith(scene_temp_prefix("s0007")) and not built[0].exists()


def test_other_seed_differs(
    scene: tuple[ScenarioFiles, RecordedTracks], other_seed: RecordedTracks
) -> None:
    _, tr = scene
    assert not _equal(tr, other_seed)


def test_heading_matches_motion(scene: tuple[ScenarioFiles, RecordedTracks]) -> None:
    _, tr = scene
    nxt = _consecutive(tr)
    dx = np.diff(tr.x)[nxt]
    dy = np.diff(tr.y)[nxt]
    h = tr.heading[:-1][nxt]
    kinds = tr.agent_type[tr.row_agent[:-1][nxt]]
    moving = np.hypot(dx, dy) > 0.05
    for kind in ("pedestrian", "vehicle"):
        sel = moving & (kinds == kind)
        assert sel.sum() > 100, kind
        c = np.cos(np.arctan2(dy[sel], dx[sel]) - h[sel])
        assert np.mean(c > 0.9) > 0.9, kind


def test_positions_in_bounds(scene: tuple[ScenarioFiles, RecordedTracks]) -> None:
    files, tr = scene
    xmin, ymin, xmax, ymax = net_bounds(files.net)
    margin = 5.0
    assert np.all((tr.x > xmin - margin) & (tr.x < xmax + margin))
    assert np.all((tr.y > ymin - margin) & (tr.y < ymax + margin))
    # Speeds are physical (no teleports): pedestrians < 3 m/s most of the time, vehicles < 25 m/s.
    nxt = _consecutive(tr)
    speed = np.hypot(np.diff(tr.x), np.diff(tr.y))[nxt] / CFG.step_s
    kinds = tr.agent_type[tr.row_agent[:-1][nxt]]
    assert np.all(speed[kinds == "vehicle"] < 25.0)
    assert np.mean(speed[kinds == "pedestrian"] < 3.0) > 0.99


def test_pedestrians_cross_streets(scene: tuple[ScenarioFiles, RecordedTracks]) -> None:
    # Streets run along the junction rows and columns; a pedestrian whose track passes from
    # one side of such a line to the other has crossed the street.
    _, tr = scene
    nxt = _consecutive(tr)
    is_ped = (tr.agent_type[tr.row_agent] == "pedestrian")[:-1] & nxt
    crossed: set[int] = set()
    for coord, lines in ((tr.x, np.unique(tr.junctions[:, 0])), (tr.y, np.unique(tr.junctions[:, 1]))):
        for c in lines:
            side = np.sign(coord - c)
            flips = is_ped & (side[1:] * side[:-1] < 0)
            crossed.update(tr.row_agent[:-1][flips].tolist())
    assert len(crossed) >= 3


def test_step_bare(scene: tuple[ScenarioFiles, RecordedTracks]) -> None:
    files, _ = scene
    assert step_bare(files, CFG, 1) == CFG.warmup_steps + CFG.n_frames


def test_config_bad_value_names_field() -> None:
    with pytest.raises(ConfigError, match=r"^sumo\.grid_number: .*>= 2.*got 1$"):
        SumoGridConfig(grid_number=1)
    with pytest.raises(ConfigError, match=r"^sumo\.grid_number: expected an integer <= 30, got 31$"):
        SumoGridConfig(grid_number=31)
    with pytest.raises(ConfigError, match=r"^sumo\.step_s: "):
        SumoGridConfig(step_s=0.0)
    with pytest.raises(ConfigError, match=r"^sumo\.lanes: "):
        SumoGridConfig(lanes=True)
    with pytest.raises(ConfigError, match=r"^sumo\.duration_s: expected a number in \(0, 86400\] seconds, got -5\.0$"):
        from_dict(SumoGridConfig, {"duration_s": -5}, "sumo")
    with pytest.raises(ConfigError, match=r"^sumo\.warmup_s: expected a multiple of step_s=0\.1 seconds, got 10\.05$"):
        from_dict(SumoGridConfig, {"warmup_s": 10.05}, "sumo")
    with pytest.raises(ConfigError, match=r"^sumo\.vehicle_period_s: "):
        from_dict(SumoGridConfig, {"vehicle_period_s": "fast"}, "sumo")
    with pytest.raises(ConfigError, match=r"^sumo\.grid_length: expected a number in \[30, 10000\] metres, got nan$"):
        from_dict(SumoGridConfig, {"grid_length": float("nan")}, "sumo")
    # Types are checked where the table is read, naming the table given.
    with pytest.raises(ConfigError, match=r"^scene\.sumo\.lanes: expected an integer, got 1\.5$"):
        from_dict(SumoGridConfig, {"lanes": 1.5}, "scene.sumo")
    with pytest.raises(ConfigError, match=r"^sumo: expected a table"):
        from_dict(SumoGridConfig, [("lanes", 2)], "sumo")


def test_config_unknown_key_names_key() -> None:
    with pytest.raises(ConfigError, match=r"^sumo\.grid_size: unknown key"):
        from_dict(SumoGridConfig, {"grid_size": 3}, "sumo")
    cfg = from_dict(SumoGridConfig, {"grid_length": 80, "duration_s": 30}, "sumo")
    assert cfg.grid_length == 80.0 and isinstance(cfg.grid_length, float)
    assert cfg.n_frames == 300


def test_tool_failure_is_generation_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    home = tmp_path / "fake_sumo"
    (home / "bin").mkdir(parents=True)
    (home / "tools").mkdir()
    tool = home / "bin" / "netgenerate"
    tool.write_text("#!/bin/sh\necho 'Error: something went wrong' >&2\nexit 1\n")
    tool.chmod(0o755)
    monkeypatch.setattr(sumo_scenario, "sumo_home", lambda: home)
    with pytest.raises(GenerationError, match=r"netgenerate.*seed 7.*something went wrong"):
        build_scenario(CFG, 7, tmp_path / "work")


def test_sumo_failure_is_generation_error(scene: tuple[ScenarioFiles, RecordedTracks]) -> None:
    files, _ = scene
    bad = ScenarioFiles(net=files.net, routes=(files.net.parent / "missing.rou.xml",))
    with pytest.raises(GenerationError, match=r"seed 4"):
        record(bad, CFG, 4)
    # libsumo was closed: a new simulation can start in the same process.
    assert step_bare(files, SumoGridConfig(duration_s=1.0, warmup_s=0.0), 1) == 10
