"""Controls: a submission scored on test inputs altered so that one thing it should read carries no
information, to show that it reads it.

``shuffled-target``: every test window's target sensor track (both resamplings) is another
window's of the same split, by a seeded derangement (no window keeps its own), everything else of
the window as it was; the window is scored against its own truth. A model that reads the target's
track scores much worse under it; a floor that ignores the track scores the same. The record is a
control row (``extra.control``), never a submission.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from oostraj_bench.data.samples import Inputs
from oostraj_bench.evaluation.per_window import protocol_rng
from oostraj_bench.infra.errors import ConfigError

#: The controls ``oostraj evaluate --control`` knows.
CONTROLS = ("shuffled-target",)
#: The protocol stream of the control's draw (0 and 1 are the per-window protocol's).
CONTROL_STREAM = 2
#: What a control adds to the record's name.
CONTROL_SUFFIX = {"shuffled-target": " (control: shuffled target)"}


def check_control(name: str | None) -> str | None:
    """``name`` if it is a known control (or None), else a one-line ConfigError."""
    if name is not None and name not in CONTROLS:
        raise ConfigError(f"--control {name!r}: expected one of {', '.join(CONTROLS)}")
    return name


def shuffled_source(n: int, seed: int, task_hash: str) -> np.ndarray:
    """(n,) the window whose target track each window gets: a seeded derangement of ``range(n)``
    (a cyclic shift of a seeded permutation, so no window keeps its own), from the run's seed and
    the task's content hash.

    Raises:
        ConfigError: fewer than 2 windows (no other window to take a track from).
    """
    if n < 2:
        raise ConfigError(f"--control shuffled-target: {n} test window(s); the control needs at least 2")
    order = protocol_rng(seed, task_hash, CONTROL_STREAM).permutation(n)
    src = np.empty(n, np.int64)
    src[order] = np.roll(order, 1)
    return src


def apply_control(name: str, inputs: Inputs, seed: int, task_hash: str) -> tuple[Inputs, dict]:
    """The test ``inputs`` under control ``name``, and what the record keeps of it (``extra.control``).

    Args:
        name: a control of :data:`CONTROLS`.
        inputs: the B test windows' inputs.
        seed: the run's seed.
        task_hash: the task's content hash.

    Returns:
        (the altered inputs, ``{"name": ..., "stream": ...}``).
    """
    check_control(name)
    src = shuffled_source(len(inputs), seed, task_hash)
    altered = dataclasses.replace(inputs, target_sensor=np.ascontiguousarray(inputs.target_sensor[src]),
                                  target_sensor_nearest=np.ascontiguousarray(inputs.target_sensor_nearest[src]))
    return altered, {"name": name, "stream": CONTROL_STREAM}
