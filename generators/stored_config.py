"""What ``dataset.json`` stores of a synthetic task config: every default filled in, and the
stored-key rules that keep a published dataset's identity when the code gains an option (the
tables' keys as of identity v1 and v2)."""

from __future__ import annotations

import dataclasses
import json
from typing import Any


from oostraj_bench.infra.config import to_dict
from oostraj_bench.data.samples import window_spec
from oostraj_bench.geometry.noise import GpsNoiseConfig
from oostraj_bench.generators.task_config import GenerationConfig, parse_config





#: The keys each of these tables had in the v1 tasks. A config that sets no later key away from
#: its default is stored in ``dataset.json`` without the later keys, so that every v1 dataset
#: keeps its config, and so its identity, when the code gains options; any other config is
#: stored in full.
V1_KEYS = {
    "task": ("name", "seed", "n_scenes", "split_fractions", "source", "description"),
    "camera": ("mode", "fx", "fy", "cx", "cy", "width", "height", "mount_height_m", "pitch_deg", "roll_deg",
               "offset_m", "yaw_jitter_deg", "forward_m"),
    "windows": ("t_obs", "t_pred", "stride", "max_context", "min_context", "max_targets_per_start", "protocol"),
}


#: The keys of the tables as of identity v2 (the v2 tasks). A key added since is stored in
#: ``dataset.json`` only where a config sets it away from its default, so that every dataset made
#: before keeps its stored config, and so its identity, when the code gains an option. The scene
#: sources' tables keep theirs in the registry (:attr:`generators.sources.SceneSource.stored_keys`).
V2_KEYS = {
    "task": V1_KEYS["task"] + ("world_transform", "world_shift_m"),
    "camera": V1_KEYS["camera"] + ("placement", "lateral_m", "min_separation_m", "min_separation_deg"),
    "windows": V1_KEYS["windows"] + ("leak_free", "calib_history_s", "calib_max_agents", "calib_stride"),
}


#: The ``[noise.gps]`` keys added after identity v2 (the shared error, the phone share): stored in
#: ``dataset.json`` only where a config sets them away from their defaults, so that a dataset made
#: before keeps its stored config, and so its identity.
GPS_LATER_KEYS = ("shared_sigma_m", "shared_length_m", "shared_tau_s", "phone_share")


def _gps_stored(gps: GpsNoiseConfig) -> dict[str, Any]:
    """``[noise.gps]`` as stored: a key of :data:`GPS_LATER_KEYS` only away from its default."""
    d = to_dict(gps)
    default = to_dict(GpsNoiseConfig())
    return {k: v for k, v in d.items() if k not in GPS_LATER_KEYS or v != default[k]}


def noise_config(cfg: GenerationConfig) -> dict[str, Any]:
    """The sensor-noise part of the config, as stored in ``dataset.json``: the agents' sensor and,
    with ego inputs, the odometry model of the camera vehicle too (its GPS is the agents')."""
    out: dict[str, Any] = {"sensor": cfg.sensor}
    out[cfg.sensor] = _gps_stored(cfg.gps) if cfg.sensor == "gps" else to_dict(cfg.odometry)
    if cfg.camera.ego_inputs:
        out["gps"], out["odometry"] = _gps_stored(cfg.gps), to_dict(cfg.odometry)
    return out


def _stored(obj: Any, keys: tuple[str, ...] | None) -> dict[str, Any]:
    """``obj`` (a config table's dataclass) as ``dataset.json`` stores it: every key of ``keys``
    (those of identity v2), and a later key only where it is set away from its default; every
    key where ``keys`` is None."""
    d = to_dict(obj)
    if keys is None:
        return d
    defaults = {f.name: f.default for f in dataclasses.fields(obj) if f.default is not dataclasses.MISSING}
    return {k: v for k, v in d.items()
            if k in keys or k not in defaults or v != json.loads(json.dumps(defaults[k]))}


def _later_keys_set(obj: Any, table: str) -> bool:
    """Whether the dataclass ``obj`` of config table ``table`` sets a post-v1 key away from its default."""
    d = to_dict(obj)
    defaults = {f.name: f.default for f in dataclasses.fields(obj) if f.default is not dataclasses.MISSING}
    return any(k not in V1_KEYS[table] and (k not in defaults or v != json.loads(json.dumps(defaults[k])))
               for k, v in d.items())


def normalized_config(cfg: GenerationConfig, raw: dict[str, Any]) -> dict[str, Any]:
    """The full config with every default filled in, as stored in ``dataset.json`` (a v1-shaped
    config without the post-v1 keys: :data:`V1_KEYS`); the scene source's table under its name."""
    tables = {"task": cfg.task, "camera": cfg.camera, "windows": window_spec(raw)}
    full = any(_later_keys_set(obj, name) for name, obj in tables.items())
    stored = {name: _stored(obj, V2_KEYS.get(name)) if full
              else {k: v for k, v in to_dict(obj).items() if k in V1_KEYS[name]}
              for name, obj in tables.items()}
    source = cfg.source
    return {
        "task": stored["task"],
        source.table: _stored(cfg.scene, source.stored_keys),
        "camera": stored["camera"],
        "visibility": to_dict(cfg.visibility), "noise": noise_config(cfg), "buildings": to_dict(cfg.buildings),
        "windows": stored["windows"],
    }


def normalize_config(config: dict[str, Any]) -> dict[str, Any]:
    """The parsed task TOML ``config`` as ``dataset.json`` stores it (every default filled in)."""
    return normalized_config(parse_config(config), config)
