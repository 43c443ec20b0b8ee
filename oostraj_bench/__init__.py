"""oostraj-bench: the benchmark suite for out-of-sight trajectory prediction.

The library holds the schema, storage, camera maths, noise models, windows, metrics, the model
protocol, the harness, the task registry, result records and leaderboard rendering. It never
imports ``generators`` or ``baselines`` at module scope.
"""

__version__ = "0.1.0"
