"""Reading pickles from elsewhere (the paper's preprocessed ``.pkl`` files) without running code.

Plain :func:`pickle.load` calls whatever a file names. :func:`load_restricted` admits only
plain containers and scalars, numpy arrays, dtypes and scalars, and torch tensors (whose storage
bytes are read back with ``torch.load(weights_only=True)``); any other global, and any persistent
id, is refused with a :class:`~oostraj_bench.infra.errors.DataError` naming the file and the global,
before it is called. Nothing it admits can allocate more than the file holds: ``bytes`` and
``bytearray`` may only copy data (never ``bytes(2**42)``), ``range`` is not admitted (so no
container can be filled from it), and a file over :data:`MAX_FILE_BYTES` is refused unread.
"""

from __future__ import annotations

import _compat_pickle
import io
import pickle
from pathlib import Path
from typing import Any

from oostraj_bench.infra.errors import DataError

#: (module, name) pairs a pickle may reference.
ALLOWED: frozenset[tuple[str, str]] = frozenset({
    ("builtins", n) for n in ("dict", "list", "tuple", "set", "frozenset", "int", "float", "complex", "str", "bytes",
                              "bytearray", "bool", "slice")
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


#: The largest pickle read (bytes): the paper's files are tens of megabytes.
MAX_FILE_BYTES = 4 << 30


def _copy_only(kind: type) -> Any:
    """``bytes``/``bytearray`` that only copy given data: an integer (a size to allocate) is refused."""

    def make(*args: Any) -> Any:
        if args and not isinstance(args[0], (bytes, bytearray, str)):
            raise DataError(f"refused to unpickle {kind.__name__}({type(args[0]).__name__}): only copies of data are allowed")
        return kind(*args)

    return make


def _small_shape(shape: Any, what: str) -> None:
    n = 1
    for d in (shape if isinstance(shape, (tuple, list)) else (shape,)):
        if not isinstance(d, int) or d < 0:
            raise DataError(f"refused to unpickle {what} with shape {shape!r}")
        n *= d
    if n > 1:
        raise DataError(f"refused to unpickle {what} with shape {shape!r}: arrays must carry their data")


class _NDArrayRef:
    """Stands for ``numpy.ndarray`` in a pickle: usable as the type of ``_reconstruct``; called
    directly (which would allocate a shape of the file's choosing) only for empty arrays."""

    def __call__(self, shape: Any = (0,), *args: Any, **kw: Any) -> Any:
        import numpy as np

        _small_shape(shape, "numpy.ndarray")
        return np.ndarray(shape, *args, **kw)


_NDARRAY = _NDArrayRef()


def _reconstruct(module: str) -> Any:
    def rebuild(subtype: Any, shape: Any, dtype: Any) -> Any:
        import importlib

        import numpy as np

        _small_shape(shape, "numpy array")  # numpy writes (0,): the data comes with __setstate__
        real = importlib.import_module(module)._reconstruct
        return real(np.ndarray if subtype is _NDARRAY else subtype, shape, dtype)

    return rebuild


#: Admitted globals that are replaced by a guarded version.
GUARDED: dict[tuple[str, str], Any] = {
    ("builtins", "bytes"): _copy_only(bytes),
    ("builtins", "bytearray"): _copy_only(bytearray),
    ("numpy", "ndarray"): _NDARRAY,
    ("numpy.core.multiarray", "_reconstruct"): _reconstruct("numpy.core.multiarray"),
    ("numpy._core.multiarray", "_reconstruct"): _reconstruct("numpy._core.multiarray"),
}


def _torch_storage_from_bytes(b: bytes) -> Any:
    """The storage of a tensor pickled with plain pickle, read with torch's weights-only loader."""
    import torch

    try:
        return torch.load(io.BytesIO(b), weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch's loader raises RuntimeError, AssertionError, ... on bad bytes
        raise DataError(f"a tensor's storage is not readable ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that resolves only :data:`ALLOWED` globals."""

    def __init__(self, file: Any, source: str) -> None:
        super().__init__(file)
        self.source = source

    def find_class(self, module: str, name: str) -> Any:  # noqa: D401 - pickle's API
        if (module, name) in _compat_pickle.NAME_MAPPING:  # protocol 0-2 files name Python 2 modules
            module, name = _compat_pickle.NAME_MAPPING[(module, name)]
        elif module in _compat_pickle.IMPORT_MAPPING:
            module = _compat_pickle.IMPORT_MAPPING[module]
        if (module, name) not in ALLOWED:
            raise DataError(f"{self.source}: refused to unpickle {module}.{name}: only arrays, tensors and plain "
                            "containers are allowed (the file may hold code)")
        if (module, name) == ("torch.storage", "_load_from_bytes"):
            return _torch_storage_from_bytes
        if (module, name) in GUARDED:
            return GUARDED[(module, name)]
        return super().find_class(module, name)

    def persistent_load(self, pid: Any) -> Any:
        raise DataError(f"{self.source}: refused to unpickle a persistent id ({type(pid).__name__})")


def load_restricted(path: str | Path) -> Any:
    """Unpickle ``path`` with :class:`RestrictedUnpickler`; a broken file is a one-line DataError."""
    p = Path(path)
    try:
        if p.stat().st_size > MAX_FILE_BYTES:
            raise DataError(f"{p}: {p.stat().st_size} bytes, over the {MAX_FILE_BYTES} bytes a pickle may have here")
        with p.open("rb") as fh:
            return RestrictedUnpickler(fh, str(p)).load()
    except DataError as exc:
        if str(p) in str(exc):
            raise
        raise DataError(f"{p}: {exc}") from None
    except FileNotFoundError:
        raise DataError(f"{p}: file not found") from None
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, ImportError, IndexError,
            KeyError, OverflowError, RecursionError, UnicodeDecodeError) as exc:
        raise DataError(f"{p}: not a readable pickle ({type(exc).__name__}: {' '.join(str(exc).split())})") from None
    except MemoryError:   # a corrupted length field asks for more memory than there is
        raise DataError(f"{p}: not a readable pickle (a length in it is larger than memory: corrupted)") from None
