"""What made a dataset: the package and numerical stack versions and the CPU dispatch in use.

``dataset.json``'s ``created_with`` holds :func:`created_with`; it is not part of the task's
identity (:mod:`oostraj_bench.data.identity`): the identity is what the bytes are, this says
what wrote them, so that a drift has a place to look first (``oostraj info`` prints it).
"""

from __future__ import annotations

import os
import platform
from importlib import metadata
from typing import Any

from oostraj_bench.infra.version import __version__

#: The numerical stack pinned in ``constraints.txt`` whose versions a dataset records.
STACK = ("numpy", "scipy", "opencv-python-headless", "pyarrow", "torch", "highway-env", "gymnasium",
         "eclipse-sumo", "libsumo", "pymap3d")
#: Environment variables that choose kernels (recorded where set).
DISPATCH_VARIABLES = ("NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES", "OPENCV_CPU_DISABLE",
                      "OPENBLAS_CORETYPE", "ATEN_CPU_CAPABILITY")


def stack_versions() -> dict[str, str | None]:
    """Installed version of each package of :data:`STACK` (None where it is not installed)."""
    out: dict[str, str | None] = {}
    for name in STACK:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def numpy_dispatch() -> dict[str, Any]:
    """numpy's baseline and the dispatch targets this CPU runs (``X86_V3``, ``X86_V4``, ...)."""
    import numpy as np

    try:
        from numpy._core._multiarray_umath import __cpu_baseline__, __cpu_dispatch__, __cpu_features__
    except ImportError:  # numpy < 2
        from numpy.core._multiarray_umath import __cpu_baseline__, __cpu_dispatch__, __cpu_features__
    del np
    return {"baseline": list(__cpu_baseline__), "active": [d for d in __cpu_dispatch__ if __cpu_features__.get(d)]}


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; the platform's processor string elsewhere): where
    two machines' figures differ in the last digits, their BLAS kernels are the first suspect."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict[str, Any]:
    """What a record keeps of the machine that made it: the CPU model and numpy's active dispatch."""
    return {"cpu": cpu_model(), "numpy_dispatch": numpy_dispatch()["active"]}


def created_with() -> dict[str, Any]:
    """``dataset.json``'s ``created_with``: this package's version, the stack's, the machine and
    numpy's active dispatch, and any kernel-choosing environment variable that is set."""
    return {
        "oostraj_bench": __version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "stack": stack_versions(),
        "numpy_dispatch": numpy_dispatch(),
        "environment": {k: os.environ[k] for k in DISPATCH_VARIABLES if k in os.environ},
    }


def describe(created: str | dict[str, Any]) -> list[str]:
    """``created_with`` as text lines (an older dataset stores a plain string)."""
    if isinstance(created, str):
        return [created]
    stack = ", ".join(f"{k} {v}" for k, v in created.get("stack", {}).items() if v)
    dispatch = created.get("numpy_dispatch", {})
    lines = [f"oostraj-bench {created.get('oostraj_bench')} on {created.get('machine')} (Python {created.get('python')})",
             stack,
             f"numpy dispatch: baseline {' '.join(dispatch.get('baseline', []))}; "
             f"active {' '.join(dispatch.get('active', [])) or 'none'}"]
    env = created.get("environment") or {}
    if env:
        lines.append("environment: " + ", ".join(f"{k}={v}" for k, v in env.items()))
    return lines
