"""Tasks: named, versioned benchmark specs (:class:`TaskSpec`) in a :class:`Registry`, in the manner
of Gymnasium's ``register(id, entry_point)``; the built-in ones are
:mod:`oostraj_bench.evaluation.catalogue`'s.

A task is a config (TOML: source, generator config, seed, splits, window spec) plus the dotted
paths of the functions that produce its data and fill its config's defaults. Synthetic data is
generated on first use into the cache (``$OOSTRAJ_HOME``, default ``~/.cache/oostraj``) under the
hash of the task's config; the dataset's own ``content_hash`` then identifies the data.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Mapping

from oostraj_bench.infra.config import load_config_file
from oostraj_bench.infra.errors import ConfigError, TaskError
from oostraj_bench.infra.names import check_task_name, import_name


@dataclass(frozen=True)
class TaskSpec:
    """A registered task: ``id``, one-line summary, its config resource and its data producer.

    ``config`` is ``package/relative/path.toml`` inside an installed package (or an absolute
    path); ``producer`` is the ``module:function`` that writes the dataset, called as
    ``producer(config: dict, out: Path, workers: int, progress: bool) -> str`` (content hash),
    and ``normalizer`` the one that fills the config's defaults as the dataset stores it
    (``normalizer(config: dict) -> dict``); an empty ``producer`` marks a real-data task, whose data the user imports with ``importer``
    (a name of :data:`oostraj_bench.datasets.registry.IMPORTERS`: ``oostraj import IMPORTER``) and
    passes with ``--data``. ``deprecated``: why the task should no longer be used ("" for a
    current task); a deprecated task stays registered so that its records can be reproduced.
    ``fixed_camera``: every scene is seen by the same camera, train and test alike (the paper's
    regime); the board declares it so, and the task is exempt from the distinct-camera rule,
    which it exists to break.
    """

    id: str
    summary: str
    config: str
    producer: str = ""
    deprecated: str = ""
    importer: str = ""
    fixed_camera: bool = False
    normalizer: str = ""


class Registry:
    """A mapping of task ids to :class:`TaskSpec`; :func:`default_registry` holds the built-ins."""

    def __init__(self, specs: tuple[TaskSpec, ...] = ()) -> None:
        self._specs: dict[str, TaskSpec] = {}
        for s in specs:
            self.register(s)

    def register(self, spec: TaskSpec) -> None:
        if spec.id in self._specs:
            raise TaskError(f"task {spec.id!r} is already registered")
        self._specs[spec.id] = spec

    def get(self, task_id: str) -> TaskSpec:
        try:
            return self._specs[task_id]
        except KeyError:
            raise TaskError(f"unknown task {task_id!r} (known: {', '.join(sorted(self._specs))}; see 'oostraj tasks')") from None

    def ids(self) -> list[str]:
        """The task ids, sorted by name."""
        return sorted(self._specs)

    def registration_order(self) -> list[str]:
        """The task ids in the order they were registered (the built-ins: the static task first,
        its variants, the moving-camera ones, the highway last; the boards show tasks so)."""
        return list(self._specs)

    def has(self, task_id: str) -> bool:
        """Whether ``task_id`` is registered."""
        return task_id in self._specs


def read_task_config(spec: TaskSpec) -> dict[str, Any]:
    """Parse the task's TOML config (from its package resource or file path)."""
    if os.path.isabs(spec.config):
        return load_config_file(spec.config)
    pkg, _, rel = spec.config.partition("/")
    try:
        res = resources.files(import_name(pkg)).joinpath(rel)
        with resources.as_file(res) as p:
            return load_config_file(p)
    except ModuleNotFoundError:
        raise TaskError(f"task {spec.id!r}: package {pkg!r} of its config is not installed") from None


def home() -> Path:
    """The cache root: ``$OOSTRAJ_HOME`` or ``~/.cache/oostraj``."""
    return Path(os.environ.get("OOSTRAJ_HOME") or Path.home() / ".cache" / "oostraj")


def config_hash(config: dict[str, Any]) -> str:
    """sha256 (hex) of a config's canonical JSON."""
    return hashlib.sha256(json.dumps(config, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def resolve(dotted: str) -> Callable[..., Any]:
    """Import a ``module:attr`` path lazily."""
    mod, _, attr = dotted.partition(":")
    try:
        return getattr(importlib.import_module(import_name(mod)), attr)
    except (ImportError, AttributeError) as exc:
        raise TaskError(f"cannot load {dotted!r}: {exc}") from None


#: Where a maintainer gives the held-out test seed: the seed itself, or a file holding it.
TEST_SEED_ENV = "OOSTRAJ_TEST_SEED"
TEST_SEED_FILE_ENV = "OOSTRAJ_TEST_SEED_FILE"


def _repository_root() -> Path | None:
    """The source checkout this package runs from (the folder holding ``.git`` above it), if any."""
    root = Path(__file__).resolve().parents[2]
    return root if (root / ".git").exists() else None


def _parse_seed(text: str, where: str) -> int:
    text = text.strip()
    if not (text.isascii() and text.isdigit()) or len(text) > 200:
        raise ConfigError(f"{where}: expected a decimal integer >= 0 (the value is not echoed here)")
    return int(text)


def held_out_test_seed(environ: Mapping[str, str] | None = None) -> int | None:
    """The maintainer's held-out test seed, or None: ``$OOSTRAJ_TEST_SEED`` (a decimal integer >= 0;
    a large random one, e.g. 128 bits, cannot be guessed) or the contents of the file named by
    ``$OOSTRAJ_TEST_SEED_FILE``, which must lie outside the repository. It redraws the test
    split's scenes at generation and is never stored in a dataset. Errors never echo it.
    """
    env = os.environ if environ is None else environ
    value, path = env.get(TEST_SEED_ENV, ""), env.get(TEST_SEED_FILE_ENV, "")
    if value and path:
        raise ConfigError(f"{TEST_SEED_ENV} and {TEST_SEED_FILE_ENV}: both are set; set only one")
    if value:
        return _parse_seed(value, TEST_SEED_ENV)
    if not path:
        return None
    p = Path(path).expanduser().resolve()
    root = _repository_root()
    if root is not None and p.is_relative_to(root):
        raise ConfigError(f"{TEST_SEED_FILE_ENV}: {p} is inside the repository {root}; keep the held-out seed outside it")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{TEST_SEED_FILE_ENV}: cannot read {p}: {exc.__class__.__name__}") from None
    return _parse_seed(text, f"{TEST_SEED_FILE_ENV} ({p})")


def cache_path(task_id: str, config: dict[str, Any]) -> Path:
    """Where the cache keeps the dataset of ``task_id`` generated from ``config``; under a held-out
    test seed (:func:`held_out_test_seed`) a folder of its own, named by a digest of the seed, so
    that public and held-out data never share a cache entry."""
    check_task_name(task_id, "task name")
    key = config_hash(config)[:16]
    seed = held_out_test_seed()
    if seed is not None:
        key += "-held-out-" + hashlib.sha256(f"oostraj held-out test seed\n{seed}".encode()).hexdigest()[:12]
    return home() / "datasets" / task_id / key


def stored_config(spec: TaskSpec, config: dict[str, Any]) -> dict[str, Any]:
    """``config`` as a dataset of ``spec``'s kind stores it: with every default filled in for a
    synthetic task, as given for a real-data import."""
    return resolve(spec.normalizer)(config) if spec.normalizer else config


