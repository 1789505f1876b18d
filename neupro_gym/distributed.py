"""Work on Ray: a local Ray or a cluster runs dataset generation and experiment sweeps.

Ray is an optional extra (``pip install -e '.[ray]'``). :func:`ray_session` starts a local Ray
for ``"local"`` or connects to a running cluster for an address (``"auto"`` on a cluster's node,
``"ray://head:10001"`` from outside), and shuts down only what it started;
:func:`ordered_map` runs jobs on Ray actors and gives the results back in job order, so what a
driver writes from them is the same whatever ran them. Every node needs this package installed
(the same version) and, for rendering, ``MUJOCO_GL`` set as here, which the session passes on.

>>> with ray_session("local", num_cpus=2) as ray:  # doctest: +SKIP
...     ray.get(ray.remote(lambda: 1 + 1).remote())
2
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

LOCAL = "local"  # the address that starts a Ray on this machine
PASSED_ON = ("MUJOCO_GL", "PYOPENGL_PLATFORM")  # environment every Ray worker gets from us


class RayUnavailable(RuntimeError):
    """``--ray`` asked for, and Ray is not installed."""


def require_ray() -> Any:
    """The ``ray`` module, or a clear error naming the extra to install."""
    try:
        import ray
    except ImportError:
        raise RayUnavailable(
            "Ray is not installed: pip install -e '.[ray]' (or pip install 'ray==2.60.0')"
        ) from None
    return ray


@contextmanager
def ray_session(address: str = LOCAL, num_cpus: int | None = None) -> Iterator[Any]:
    """Ray, initialised for ``address`` (``"local"``: a new Ray on this machine with
    ``num_cpus``, default all; else a running cluster), shut down afterwards if this started it.
    A Ray already initialised in this process is used as it is."""
    ray = require_ray()
    started = not ray.is_initialized()
    if started:
        env = {name: os.environ[name] for name in PASSED_ON if name in os.environ}
        ray.init(
            address=None if address == LOCAL else address,
            num_cpus=num_cpus if address == LOCAL else None,
            include_dashboard=False,
            log_to_driver=False,
            runtime_env={"env_vars": env},
        )
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def ordered_map(actors: Sequence[Any], method: str, jobs: Iterable[Any]) -> Iterator[Any]:
    """``actor.method(job)`` for every job, on whichever actor is free, yielded in job order.
    A job that raised raises its own exception here (not Ray's wrapper), after every result
    before it."""
    ray = require_ray()
    from ray.util import ActorPool

    results = ActorPool(list(actors)).map(
        lambda actor, job: getattr(actor, method).remote(job), list(jobs)
    )
    while True:
        try:
            yield next(results)
        except StopIteration:
            return
        except ray.exceptions.RayTaskError as error:
            raise error.cause from None
