"""The draws of a task's scenes (:class:`SceneDraw`), made up front in the parent process: per scene its simulator
seed, its camera pole (continuous placement) and the rigid transform of its world frame.

Scenes run independently in worker processes, but val/test poles must keep away from every
training pole, so all placements are decided here, from the task seed alone (and, for the test
split, a maintainer's held-out seed), before any scene runs: a scene's bytes depend only on its
draw, never on the number of workers.

* **Simulator seeds**: scene ``i`` uses ``scene_seed(task.seed, i)`` (the v1 seeds). With a
  held-out test seed the test scenes use seeds derived from it instead (a spawn key of their
  own, so no public seed of any task gives them), and so do their poles and world transforms.
* **Poles** (``[camera] placement = "continuous"``): training scenes first, each a draw of its
  own seeded stream; then each val/test scene draws from its own stream until its pole is not
  near any training pole (:func:`generators.camera_rig.separated_pole`). ``"fixed"``: one pole,
  drawn from the task seed's own stream (:func:`fixed_pole`), for every scene (a held-out test
  seed redraws the test scenes' traffic, not the pole). Poles are in the street grid's frame.
* **World transforms** (``[task] world_transform = true``): a rotation about the vertical by a
  uniform angle and a translation uniform in ``[-world_shift_m, world_shift_m]`` per axis,
  applied to every position, heading and camera pose of the scene before noise and storage, so
  that absolute coordinates say nothing about where the pole stands.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oostraj_bench.infra.errors import ConfigError
from oostraj_bench.infra.names import synthetic_scene_id
from oostraj_bench.generators.camera_rig import draw_rig, grid_junctions, separated_pole, street_pole, street_segments

#: Spawn-key tags of the per-scene random streams (an ``int`` each, for ``SeedSequence``).
CAMERA_TAG = 1
WORLD_TAG = 2
RIG_TAG = 3
HELD_OUT_TAG = 0x7E57
#: The spawn-key tag of a fixed-camera task's one pole (``[task_seed, FIXED_POLE_TAG]``).
FIXED_POLE_TAG = 0xF1C5


@dataclass(frozen=True)
class WorldTransform:
    """A rigid motion of the ground plane: rotate by ``theta`` (radians, counter-clockwise) about
    the origin, then shift by ``(dx, dy)`` metres."""

    theta: float
    dx: float
    dy: float

    def xy(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions ``x, y`` (...,) metres in the new frame."""
        c, s = np.cos(self.theta), np.sin(self.theta)
        return c * x - s * y + self.dx, s * x + c * y + self.dy

    def heading(self, h: np.ndarray) -> np.ndarray:
        """Headings ``h`` (...,) radians in the new frame, wrapped to (-pi, pi]."""
        return np.pi - np.mod(np.pi - (np.asarray(h) + self.theta), 2.0 * np.pi)

    def inverse_points(self, p: np.ndarray) -> np.ndarray:
        """Points ``p`` (..., 2) or (..., 3) metres of the new frame back in the original one (the
        height, if any, kept)."""
        p = np.asarray(p, dtype=np.float64)
        c, s = np.cos(self.theta), np.sin(self.theta)
        x, y = p[..., 0] - self.dx, p[..., 1] - self.dy
        out = p.copy()
        out[..., 0], out[..., 1] = c * x + s * y, -s * x + c * y
        return out

    def pose(self, pole: np.ndarray) -> np.ndarray:
        """A pose ``(x, y, yaw)`` (3,) in the new frame."""
        x, y = self.xy(pole[0], pole[1])
        return np.array([x, y, float(self.heading(pole[2]))])


@dataclass(frozen=True)
class SceneDraw:
    """What scene ``index`` of split ``split`` is made from.

    ``pole``: the camera's pose ``(x, y, yaw)`` in the street grid's frame (metres, radians), or
    None where the scene draws its own (junction placement, ego cameras). ``world``: the
    transform of its world frame, or None. ``held_out``: its seeds come from a held-out test seed.
    ``rig``: its camera's ``(mount_height_m, pitch_deg, roll_deg, fx, fy)`` where the task draws a
    rig per scene (:func:`generators.camera_rig.draw_rig`), else None.
    """

    index: int
    split: str
    sim_seed: int
    pole: tuple[float, float, float] | None = None
    world: WorldTransform | None = None
    held_out: bool = False
    rig: tuple[float, float, float, float, float] | None = None
    map_index: int = -1
    network: dict | None = None


def scene_seed(task_seed: int, index: int) -> int:
    """The simulator seed of scene ``index``: distinct per scene, stable across runs."""
    return int(np.random.SeedSequence([task_seed, index]).generate_state(1)[0] % (2**31 - 1))


def held_out_scene_seed(test_seed: int, index: int) -> int:
    """The simulator seed of test scene ``index`` under the held-out ``test_seed``."""
    return int(np.random.SeedSequence([test_seed, index, HELD_OUT_TAG]).generate_state(1)[0] % (2**31 - 1))


def _stream(base: list[int], tag: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(base + [tag]))


def draw_transform(rng: np.random.Generator, shift_m: float) -> WorldTransform:
    """A uniform rotation in [-pi, pi) and a shift uniform in [-shift_m, shift_m] per axis (metres)."""
    theta = rng.uniform(-np.pi, np.pi)
    dx, dy = rng.uniform(-shift_m, shift_m, size=2)
    return WorldTransform(float(theta), float(dx), float(dy))


def draw_scenes(cfg, splits: dict[str, list[int]], test_seed: int | None = None,
                maps: tuple = (), scene_map: dict[int, int] | None = None) -> tuple[SceneDraw, ...]:
    """The draws of scenes ``0 .. n_scenes - 1`` of the task config ``cfg`` (a
    :class:`generators.task_config.GenerationConfig`), split by scene index in ``splits``.

    ``test_seed``: a held-out seed that redraws the test scenes (simulator seeds, poles, world
    transforms); train and val are as without it. ``maps`` and ``scene_map``: the task's maps
    and each scene's (:func:`generators.maps.draw_maps`): a scene's pole stands beside one of its
    map's streets. Raises ConfigError (one line, naming the scene) where a val/test pole cannot
    keep away from the training poles.
    """
    seed = cfg.task.seed
    split_of = {i: s for s, ids in splits.items() for i in ids}
    cam = cfg.camera
    continuous = cam.mode == "static" and cam.placement == "continuous"
    fixed = fixed_pole(cfg) if cam.mode == "static" and cam.placement == "fixed" else None
    if continuous:
        junctions = grid_junctions(cfg.sumo.grid_number, cfg.sumo.grid_length)
        streets = street_segments(junctions, cfg.sumo.grid_length)
        centre = junctions.mean(axis=0)
    draws: dict[int, SceneDraw] = {}
    training: list[np.ndarray] = []
    order = sorted(range(cfg.task.n_scenes), key=lambda i: (split_of[i] != "train", i))
    for i in order:
        split = split_of[i]
        held = test_seed is not None and split == "test"
        base = [test_seed, i, HELD_OUT_TAG] if held else [seed, i]
        sim = held_out_scene_seed(test_seed, i) if held else scene_seed(seed, i)
        pole = fixed
        on = maps[scene_map[i]] if maps else None
        if continuous:
            rng = _stream(base, CAMERA_TAG)
            where = streets if on is None else pole_streets(on.streets, cam, f"map {on.map_id}")
            draw = lambda: street_pole(where, cam, rng)  # noqa: E731 - one stream per scene
            if split == "train" or not cam.separated:
                pole = draw()
            else:
                pole = separated_pole(draw, np.array(training).reshape(-1, 3), cam, centre,
                                      f"scene {synthetic_scene_id(i)} ({split})")
            if split == "train":
                training.append(pole)
            pole = tuple(float(v) for v in pole)
        world = draw_transform(_stream(base, WORLD_TAG), cfg.task.world_shift_m) if cfg.task.world_transform else None
        rig = draw_rig(cam, _stream(base, RIG_TAG)) if cam.rig_drawn else None
        draws[i] = SceneDraw(i, split, sim, pole, world, held, rig, -1 if on is None else on.index,
                             None if on is None else on.overrides())
    return tuple(draws[i] for i in range(cfg.task.n_scenes))


def pole_streets(streets: np.ndarray, cam, where: str) -> np.ndarray:
    """The streets (S', 2, 2) of ``streets`` (S, 2, 2) long enough for a pole ``cam.lateral_m[1]``
    from their centreline clear of both junctions; one line naming ``where`` if none is."""
    length = np.hypot(*(streets[:, 1] - streets[:, 0]).T)
    keep = streets[length > 2 * cam.lateral_m[1] + 1.0]
    if not len(keep):
        raise ConfigError(f"camera.lateral_m: {where} has no street longer than {2 * cam.lateral_m[1] + 1:g} m "
                          "to stand a pole beside")
    return keep


def fixed_pole(cfg) -> tuple[float, float, float]:
    """The one pole ``(x, y, yaw)`` (metres, radians, the street grid's frame) of a fixed-camera
    task (``camera.placement = "fixed"``): a street pole drawn from the task seed's own stream."""
    junctions = grid_junctions(cfg.sumo.grid_number, cfg.sumo.grid_length)
    rng = _stream([cfg.task.seed], FIXED_POLE_TAG)
    pole = street_pole(street_segments(junctions, cfg.sumo.grid_length), cfg.camera, rng)
    return tuple(float(v) for v in pole)


def grid_centre(cfg) -> np.ndarray:
    """The centre (2,) metres of the street grid of a SUMO task config ``cfg``."""
    return grid_junctions(cfg.sumo.grid_number, cfg.sumo.grid_length).mean(axis=0)
