"""The ``ray`` engine: every drive one Ray task that reserves its cores (``num_cpus``).

With no address a local Ray instance is started for the batch (bounded: the machine's cores, no
dashboard, a small object store) and shut down at the end whatever fails; with an address the
batch joins a running cluster (``ray start --head`` and workers: docs/batch.md) and only
disconnects. A worker that dies mid-drive is retried by Ray (``max_retries``); a drive that fails
returns its error line, which is not retried. Ctrl-C cancels the unfinished tasks (their clean-ups
run: Ray raises KeyboardInterrupt in them), waits a grace period, then force-cancels.
Every node must see the drives and the output folder at the same paths (a shared filesystem).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

from replay.batch.errors import BatchError
from replay.batch.task import DriveOutcome

T = TypeVar("T")
#: The local instance's object store: tasks hand back small records only.
OBJECT_STORE_BYTES = 128 * 1024 * 1024
STOP_GRACE_S = 10.0


def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise BatchError("--engine ray needs Ray: pip install 'canopycorr[ray]'") from None
    return ray


@contextmanager
def ray_session(address: str | None, *, num_cpus: int | None = None) -> Iterator[Any]:
    """Ray connected for the batch: an instance already connected in this process is used as it
    is; else join ``address``, or start a local instance that is shut down on the way out."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": "warning"}
    if address is None:
        kwargs.update(
            num_cpus=num_cpus or os.cpu_count() or 1, num_gpus=0, object_store_memory=OBJECT_STORE_BYTES
        )
    else:
        kwargs.pop("include_dashboard")
    try:  # "local": a new instance of our own, even beside a cluster `ray start` runs here
        ray.init(address=address or "local", **kwargs)
    except Exception as exc:  # no cluster at the address, a bad address: one line
        ray.shutdown()
        raise BatchError(f"could not start or join Ray{f' at {address}' if address else ''}: {exc}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def run_ray(
    ray: Any,
    fn: Callable[[T], DriveOutcome],
    tasks: Sequence[T],
    names: Sequence[str],
    *,
    cores_per_drive: int,
    retries: int,
    on_done: Callable[[DriveOutcome], None],
) -> None:
    """Run ``fn`` on every task as Ray tasks; ``on_done`` gets each outcome as it comes."""
    total = float(ray.cluster_resources().get("CPU", 0))
    if total < cores_per_drive:
        raise BatchError(
            f"each drive reserves {cores_per_drive} core(s) (--workers + 1) but the Ray cluster has {total:g}"
        )
    remote = ray.remote(num_cpus=cores_per_drive, max_retries=retries)(fn)
    refs = {remote.remote(task): (name, task) for name, task in zip(names, tasks, strict=True)}
    try:
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1, timeout=1.0)
            for ref in ready:
                name, task = refs.pop(ref)
                try:
                    outcome = ray.get(ref)
                except ray.exceptions.RayError as exc:  # the worker died more than max_retries times
                    reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                    path = str(getattr(getattr(task, "drive", None), "path", name))
                    outcome = DriveOutcome(
                        name, path, error=f"Ray task failed after {retries} retries: {reason}"
                    )
                on_done(outcome)
    except BaseException:
        _cancel(ray, list(refs))
        raise


def _cancel(ray: Any, refs: list[Any]) -> None:
    """Cancel unfinished tasks: KeyboardInterrupt in them first (clean-ups run), then by force."""
    for ref in refs:
        ray.cancel(ref, force=False)
    deadline = time.monotonic() + STOP_GRACE_S
    left = refs
    while left and time.monotonic() < deadline:
        _, left = ray.wait(left, num_returns=len(left), timeout=0.5)
    for ref in left:
        with contextlib.suppress(Exception):  # already finished or gone
            ray.cancel(ref, force=True)
