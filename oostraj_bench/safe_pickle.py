"""Reading pickles from elsewhere (the paper's preprocessed ``.pkl`` files) without running code.

Plain :func:`pickle.load` calls whatever a file names. :func:`load_restricted` admits only
plain containers and scalars, numpy arrays, dtypes and scalars, and torch tensors (whose storage
bytes are read back with ``torch.load(weights_only=True)``); any other global, and any persistent
id, is refused with a :class:`~oostraj_bench.errors.DataError` naming the file and the global,
before it is called.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Any

from oostraj_bench.errors import DataError

#: (module, name) pairs a pickle may reference.
ALLOWED: frozenset[tuple[str, str]] = frozenset({
    ("builtins", n) for n in ("dict", "list", "tuple", "set", "frozenset", "int", "float", "complex", "str", "bytes",
                              "bytearray", "bool", "slice", "range")
} | {
    ("collections", "OrderedDict"), ("_codecs", "encode"),
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer"),
    ("torch._utils", "_rebuild_tensor"), ("torch._utils", "_rebuild_tensor_v2"), ("torch._utils", "_rebuild_parameter"),
    ("torch.storage", "_load_from_bytes"),
    ("torch", "Size"), ("torch", "float32"), ("torch", "float64"), ("torch", "int64"), ("torch", "int32"),
    ("torch", "FloatStorage"), ("torch", "DoubleStorage"), ("torch", "LongStorage"), ("torch", "IntStorage"),
})


def _torch_storage_from_bytes(b: bytes) -> Any:
    """The storage of a tensor pickled with plain pickle, read with torch's weights-only loader."""
    import torch

    return torch.load(io.BytesIO(b), weights_only=True)


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that resolves only :data:`ALLOWED` globals."""

    def __init__(self, file: Any, source: str) -> None:
        super().__init__(file)
        self.source = source

    def find_class(self, module: str, name: str) -> Any:  # noqa: D401 - pickle's API
        if (module, name) not in ALLOWED:
            raise DataError(f"{self.source}: refused to unpickle {module}.{name}: only arrays, tensors and plain "
                            "containers are allowed (the file may hold code)")
        if (module, name) == ("torch.storage", "_load_from_bytes"):
            return _torch_storage_from_bytes
        return super().find_class(module, name)

    def persistent_load(self, pid: Any) -> Any:
        raise DataError(f"{self.source}: refused to unpickle a persistent id ({type(pid).__name__})")


def load_restricted(path: str | Path) -> Any:
    """Unpickle ``path`` with :class:`RestrictedUnpickler`; a broken file is a one-line DataError."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return RestrictedUnpickler(fh, str(p)).load()
    except DataError:
        raise
    except FileNotFoundError:
        raise DataError(f"{p}: file not found") from None
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, ImportError, IndexError) as exc:
        raise DataError(f"{p}: not a readable pickle ({type(exc).__name__}: {exc})") from None
