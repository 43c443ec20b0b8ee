"""oostraj-bench: the benchmark suite for out-of-sight trajectory prediction.

The package is layered, each layer reaching only those below it, by import or by dotted name
(``tests/test_layout.py``: every import at any depth, every entry point, no circles):

- ``infra``: atomic writes, errors, config parsing, names, progress, safe unpickling;
- ``geometry``: pinhole cameras, homographies, the sensor noise models;
- ``data``: the schema, storage and identity of datasets, task specs, and the windows cut from them;
- ``datasets``: the real-data importers (Vi-Fi, JRDB, the paper's pickles) and the export;
- ``generators`` (installed from ``generators/``): the synthetic scene sources and the pipeline;
- ``evaluation``: the task catalogue, the model protocol, metrics, scoring, the harness, records, plans;
- ``baselines`` (installed from ``baselines/``): the floors, the geometric and the learned models;
- ``board``: the leaderboard, the paper's tables, figures;
- ``cli`` and ``migrate``: the application.

The library reaches the generators and the baselines only by dotted names resolved when used (a
task names its data producer, a submission its class), never by an import statement, so that
importing it imports neither SUMO nor torch. The names a submitter needs are
importable from here (lazily): ``Inputs``, ``Truth``, ``WindowSet``, ``WindowSpec``,
``Prediction``, ``Model``, ``load_inputs``, ``read_dataset``, ``load_task``, ``evaluate``.
"""

from oostraj_bench.infra.version import __version__

_PUBLIC = {
    "Inputs": "oostraj_bench.data.samples", "Truth": "oostraj_bench.data.samples",
    "WindowSet": "oostraj_bench.data.samples", "WindowSpec": "oostraj_bench.data.samples",
    "Prediction": "oostraj_bench.evaluation.protocol", "Model": "oostraj_bench.evaluation.protocol",
    "load_inputs": "oostraj_bench.evaluation.submission", "read_dataset": "oostraj_bench.data.storage",
    "load_task": "oostraj_bench.evaluation.task_data", "evaluate": "oostraj_bench.evaluation.harness",
}

__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str):
    """The public names, imported on first use (``import oostraj_bench`` stays light)."""
    if name in _PUBLIC:
        import importlib

        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'oostraj_bench' has no attribute {name!r}")
