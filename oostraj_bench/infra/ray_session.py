"""A Ray session for a command: join the cluster that is named, else start a loopback-only local one.

``generate --backend ray`` and ``run-plan --backend ray`` both go through :func:`ray_session`.
Ray itself refuses ``num_cpus`` when it joins an existing cluster ("When connecting to an
existing cluster, num_cpus and num_gpus must not be provided"), so the two cases are told apart
here, before ``ray.init``: an address (``--ray-address``, else ``$RAY_ADDRESS``) joins that
cluster with its own resources; none starts a Ray on this machine with ``workers`` CPUs, bound to
127.0.0.1 (nothing outside the machine can reach it).
"""

from __future__ import annotations

import contextlib
import os
import signal
from typing import Any, Iterator

from oostraj_bench.infra.errors import ConfigError
from oostraj_bench.infra.processes import reclaim_sigterm

RAY_ADDRESS_ENV = "RAY_ADDRESS"


#: How often Ray runs a task again whose worker died (killed, out of memory, a lost node): every
#: task of this package (a scene, a fit) is seeded, so a retry gives the same bytes and records.
RAY_RETRIES = 3


def ray_address(explicit: str | None = None) -> str | None:
    """The cluster to join: ``explicit`` (``--ray-address``), else ``$RAY_ADDRESS``, else None (a
    local Ray is started). An empty string counts as none; ``auto`` and ``HOST:PORT`` and
    ``ray://HOST:PORT`` are passed to Ray as they are."""
    addr = explicit if explicit is not None else os.environ.get(RAY_ADDRESS_ENV)
    addr = (addr or "").strip()
    return addr or None


def import_ray(flag: str = "--backend ray") -> Any:
    """The ``ray`` module, or a one-line :class:`ConfigError` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError(f"{flag}: Ray is not installed (pip install 'oostraj-bench[ray]')") from None
    return ray


@contextlib.contextmanager
def ray_session(workers: int, address: str | None = None) -> Iterator[Any]:
    """Yield the ``ray`` module with a session open; close it afterwards if this call opened it.

    Args:
        workers: CPUs of the local Ray started when no cluster is named (ignored when joining:
            the cluster's own resources decide how many tasks run at once).
        address: the cluster to join (see :func:`ray_address`); None starts a local Ray.

    A session already open in this process (``ray.is_initialized()``) is used as it is. A cluster
    that cannot be reached is one :class:`ConfigError` line naming the address.
    """
    ray = import_ray()
    started = not ray.is_initialized()
    if started:
        ours = signal.getsignal(signal.SIGTERM)
        env_addr = os.environ.pop(RAY_ADDRESS_ENV, None)   # ray.init reads it itself: decided here instead
        try:
            if address is not None:
                try:
                    ray.init(address=address, log_to_driver=False, configure_logging=False)
                except (ConnectionError, RuntimeError, ValueError) as exc:
                    raise ConfigError(f"Ray cluster {address!r} (--ray-address or ${RAY_ADDRESS_ENV}): cannot "
                                      f"join it: {' '.join(str(exc).split())[:200]}") from None
            else:
                # address="local": a new Ray of our own even where a cluster already runs on this
                # machine (ray.init would join it otherwise, and refuse num_cpus)
                ray.init(address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False,
                         configure_logging=False, _node_ip_address="127.0.0.1")
        finally:
            if env_addr is not None:
                os.environ[RAY_ADDRESS_ENV] = env_addr
        reclaim_sigterm(ours)   # ray.init replaces SIGTERM's handler by its own
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def task_error_cause(ray: Any, exc: BaseException) -> BaseException | None:
    """The project's own error inside a failed Ray task (re-raised as it is), else None."""
    from oostraj_bench.infra.errors import OostrajError

    cause = getattr(exc, "cause", None) if isinstance(exc, ray.exceptions.RayTaskError) else None
    return cause if isinstance(cause, OostrajError) else None
