"""User-facing error types.

Every error a user can cause (bad config, unknown task, malformed data, a model that returns the
wrong thing) is raised as a subclass of :class:`OostrajError` with a one-line message that names
the file or field and what was expected. The CLI prints that line and exits non-zero.
"""

from __future__ import annotations


class OostrajError(Exception):
    """Base class of all errors the CLI reports as one line with a non-zero exit."""


class ConfigError(OostrajError):
    """A configuration value (TOML/JSON file, CLI option, dataclass field) is invalid."""


class DataError(OostrajError):
    """A dataset on disk (dataset.json, a Parquet file) is missing, corrupt or violates the schema."""


class ModelError(OostrajError):
    """A submitted model cannot be loaded, or returned a prediction that violates the protocol."""


class TaskError(OostrajError):
    """An unknown task id, or a task whose data cannot be produced."""


class GenerationError(OostrajError):
    """A simulator failed while generating a scene."""


class ScoringError(OostrajError):
    """A prediction could not be scored over every window (a non-finite metric)."""


class StorageError(OostrajError):
    """The disk refused a write (full, over a quota or a file-size limit, read-only): nothing was
    written in the target's place."""
