"""The task registry: named, versioned benchmark specs, in the manner of Gymnasium's ``make(id)``.

A task is a config (TOML: source, generator config, seed, splits, window spec) plus the dotted
path of the function that produces its data. Synthetic data is generated on first use into the
cache (``$OOSTRAJ_HOME``, default ``~/.cache/oostraj``) under the hash of the task's config; the
dataset's own ``content_hash`` then identifies the data. Generators are found lazily by dotted
path: this module never imports ``generators`` at module scope.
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
from oostraj_bench.infra.errors import ConfigError, DataError, TaskError
from oostraj_bench.infra.names import check_task_name, import_name
from oostraj_bench.data.storage import Dataset, read_dataset


@dataclass(frozen=True)
class TaskSpec:
    """A registered task: ``id``, one-line summary, its config resource and its data producer.

    ``config`` is ``package/relative/path.toml`` inside an installed package (or an absolute
    path); ``producer`` is the ``module:function`` that writes the dataset, called as
    ``producer(config: dict, out: Path, workers: int, progress: bool) -> str`` (content hash);
    an empty ``producer`` marks a real-data task, whose data the user imports with ``importer``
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
    producer: str = "generators.pipeline:generate"
    deprecated: str = ""
    importer: str = ""
    fixed_camera: bool = False


#: The data producer of synthetic task configs.
DEFAULT_PRODUCER = "generators.pipeline:generate"


#: Why the v1 tasks are deprecated (issue 11): shown by ``oostraj tasks`` and on the board.
V1_DEPRECATED = ("v1: test windows overlap (future-GPS and masked cross-window leaks), scene pooling unchecked, "
                 "test cameras may equal training cameras; use the v2 tasks")
#: The same for the moving-camera v1 tasks (issue 12).
V1_EGO_DEPRECATED = ("v1: test windows overlap (future-GPS leak); no ego signals in the inputs; the camera vehicle "
                     "stopped most of the time (urban); targets mostly beyond 50 m, dots on the horizon (highway); "
                     "use synth-urban-ego-v2 and synth-highway-ego-v2")

_BUILTIN = (
    TaskSpec("synth-urban-static-v2",
             "SUMO grid, pedestrians and vehicles, a pole-mounted camera anywhere beside the streets; leak-free "
             "val/test windows, val/test cameras kept from training ones, per-scene world frames",
             "generators/configs/synth-urban-static-v2.toml"),
    TaskSpec("synth-urban-static-v2-mini",
             "a small synth-urban-static-v2 for the demo and the tests (seconds to generate)",
             "generators/configs/synth-urban-static-v2-mini.toml"),
    TaskSpec("synth-urban-static-fixed-v2",
             "the paper's regime: every scene, train and test alike, seen by the same pole beside a street; "
             "leak-free val/test windows; fixed-camera (exempt from the distinct-camera rule, which it exists "
             "to break)", "generators/configs/synth-urban-static-fixed-v2.toml", fixed_camera=True),
    TaskSpec("synth-urban-static-fixed-v2-mini",
             "a small synth-urban-static-fixed-v2 for the demo and the tests (seconds to generate)",
             "generators/configs/synth-urban-static-fixed-v2-mini.toml", fixed_camera=True),
    TaskSpec("synth-urban-masked-v2",
             "the paper's masked protocol on denser, longer SUMO grid scenes: a visible target is masked; "
             "a target is never context in an overlapping val/test window",
             "generators/configs/synth-urban-masked-v2.toml"),
    TaskSpec("synth-urban-masked-v2-mini",
             "a small synth-urban-masked-v2 for the demo and the tests (seconds to generate)",
             "generators/configs/synth-urban-masked-v2-mini.toml"),
    TaskSpec("synth-urban-static-calib-v2",
             "synth-urban-static-v2's scenes with a causal calibration history: (sensor, box) pairs of other "
             "agents seen by the camera in the 30 s before each window",
             "generators/configs/synth-urban-static-calib-v2.toml"),
    TaskSpec("synth-urban-static-calib-v2-mini",
             "a small synth-urban-static-calib-v2 for the demo and the tests (seconds to generate)",
             "generators/configs/synth-urban-static-calib-v2-mini.toml"),
    TaskSpec("synth-urban-ego-v2",
             "SUMO grid with buildings, a camera on a dedicated car that keeps driving; targets within 60 m; the car's "
             "own GPS, odometry and traffic-free plan are inputs; leak-free val/test windows",
             "generators/configs/synth-urban-ego-v2.toml"),
    TaskSpec("synth-urban-ego-v2-mini",
             "a small synth-urban-ego-v2 for the demo and the tests (seconds to generate)",
             "generators/configs/synth-urban-ego-v2-mini.toml"),
    TaskSpec("synth-highway-ego-v2",
             "highway-env 5-lane highway, cars and trucks, a 60 deg dashcam on an ego keeping the middle lane; targets "
             "within 80 m hidden by traffic or beside the view; the ego's GPS, odometry and plan are inputs",
             "generators/configs/synth-highway-ego-v2.toml"),
    TaskSpec("synth-highway-ego-v2-mini",
             "a small synth-highway-ego-v2 for the demo and the tests (seconds to generate)",
             "generators/configs/synth-highway-ego-v2-mini.toml"),
    TaskSpec("synth-urban-static-v1",
             "SUMO grid, pedestrians and vehicles, pole-mounted camera at an intersection",
             "generators/configs/synth-urban-static-v1.toml", deprecated=V1_DEPRECATED),
    TaskSpec("synth-urban-static-mini",
             "a small synth-urban-static for the demo and the tests (seconds to generate)",
             "generators/configs/synth-urban-static-mini.toml", deprecated=V1_DEPRECATED),
    TaskSpec("synth-urban-ego-v1",
             "SUMO grid with buildings, pedestrians and vehicles, camera on a moving SUMO vehicle",
             "generators/configs/synth-urban-ego-v1.toml", deprecated=V1_EGO_DEPRECATED),
    TaskSpec("synth-urban-ego-mini",
             "a small synth-urban-ego for the demo and the tests (seconds to generate)",
             "generators/configs/synth-urban-ego-mini.toml", deprecated=V1_EGO_DEPRECATED),
    TaskSpec("synth-highway-ego-v1",
             "highway-env highway, vehicles, camera on the ego vehicle facing forward",
             "generators/configs/synth-highway-ego-v1.toml", deprecated=V1_EGO_DEPRECATED),
    TaskSpec("synth-highway-ego-mini",
             "a small synth-highway-ego for the demo and the tests (seconds to generate)",
             "generators/configs/synth-highway-ego-mini.toml", deprecated=V1_EGO_DEPRECATED),
    TaskSpec("synth-urban-masked-v1",
             "the paper's masked protocol on SUMO grid scenes: a visible target is masked",
             "generators/configs/synth-urban-masked-v1.toml", deprecated=V1_DEPRECATED),
    TaskSpec("synth-urban-masked-mini",
             "a small synth-urban-masked for the demo and the tests (seconds to generate)",
             "generators/configs/synth-urban-masked-mini.toml", deprecated=V1_DEPRECATED),
    TaskSpec("vifi-paper", "Vi-Fi (real, user-supplied: oostraj import vifi), the released code's split, made deterministic",
             "oostraj_bench/datasets/configs/vifi-paper.toml", producer="", importer="vifi"),
    TaskSpec("vifi-clean", "Vi-Fi (real, user-supplied: oostraj import vifi --protocol clean), split by sequence",
             "oostraj_bench/datasets/configs/vifi-clean.toml", producer="", importer="vifi"),
    TaskSpec("jrdb-paper", "JRDB (real, user-supplied: oostraj import jrdb), the released code's split, made deterministic",
             "oostraj_bench/datasets/configs/jrdb-paper.toml", producer="", importer="jrdb"),
    TaskSpec("jrdb-clean", "JRDB (real, user-supplied: oostraj import jrdb --protocol clean), split by sequence",
             "oostraj_bench/datasets/configs/jrdb-clean.toml", producer="", importer="jrdb"),
)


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


def default_registry() -> Registry:
    """A registry of the built-in tasks."""
    return Registry(_BUILTIN)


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


#: The function that fills a synthetic task config's defaults, as its datasets store it.
NORMALIZER = "generators.pipeline:normalize_config"


def stored_config(spec: TaskSpec, config: dict[str, Any]) -> dict[str, Any]:
    """``config`` as a dataset of ``spec``'s kind stores it: with every default filled in for a
    synthetic task, as given for a real-data import."""
    return resolve(NORMALIZER)(config) if spec.producer else config


def check_official(task_id: str, config: dict[str, Any], where: str, registry: Registry | None = None,
                   stored: bool = False) -> None:
    """Refuse a config named like a registered task that is not that task's config.

    Data from an edited copy of a task's config is a custom task: it must carry its own name, or
    it would be scored and shown as the official task. ``stored``: ``config`` is already in its
    stored form (a dataset's), else it is normalised first.
    """
    reg = registry or default_registry()
    if not reg.has(task_id):
        return
    spec = reg.get(task_id)
    want = stored_config(spec, read_task_config(spec))
    got = config if stored else stored_config(spec, config)
    if config_hash(got) != config_hash(want):
        raise TaskError(f"{where}: named {task_id!r}, a registered task, but its config (hash {config_hash(got)[:12]}) "
                        f"is not that task's (hash {config_hash(want)[:12]}): an edited config is a custom task, "
                        f"give it its own [task] name")


def cached_dataset(task_id: str, workers: int = 1, progress: bool = True, registry: Registry | None = None) -> Dataset:
    """The task's dataset from the cache, generating it on first use."""
    reg = registry or default_registry()
    spec = reg.get(task_id)
    if not spec.producer:
        config = read_task_config(spec)
        protocol = (config.get("protocol") or {}).get("name", "paper")
        raise TaskError(f"task {task_id!r} uses real data that cannot be generated: import it with 'oostraj import "
                        f"{spec.importer} ROOT --out DIR --protocol {protocol}' and pass --data DIR")
    config = read_task_config(spec)
    path = cache_path(task_id, config)
    if not (path / "dataset.json").is_file():
        resolve(spec.producer)(config, path, workers=workers, progress=progress)
    try:
        return read_dataset(path)
    except DataError as exc:
        raise DataError(f"{exc} (delete {path} to regenerate)") from None
