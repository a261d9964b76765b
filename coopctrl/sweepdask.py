"""A sweep's runs on Dask: a LocalCluster on 127.0.0.1, or an existing scheduler.

Each run is one task keyed by its run id, so a task submitted twice is one task; a
worker lost mid-sweep costs no run: the scheduler gives its tasks to another worker
(tasks are idempotent: :func:`coopctrl.sweep.run_task`), and ``RETRIES`` more attempts
cover a task that itself raised.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import ExitStack
from typing import Any

from .errors import CoopCtrlError

RETRIES = 2
HOST = "127.0.0.1"


def run_on_dask(
    function: Callable[[dict], dict],
    tasks: list[dict[str, Any]],
    *,
    jobs: int,
    scheduler: str | None = None,
) -> Iterator[dict]:
    """``function(task)`` of each task on Dask, yielded as each completes."""
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as error:  # pragma: no cover - the [sweep] extra brings it
        raise CoopCtrlError(
            "--dask and --scheduler need dask.distributed: pip install 'coopctrl[sweep]'"
        ) from error
    with ExitStack() as stack:
        if scheduler is None:
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=jobs,
                    threads_per_worker=1,
                    processes=True,
                    host=HOST,
                    dashboard_address=None,
                    worker_dashboard_address=None,
                )
            )
            client = stack.enter_context(Client(cluster))
        else:
            client = stack.enter_context(_connect(Client, scheduler))
        futures = [
            client.submit(function, task, key=f"coopctrl-run-{task['run'].id}", retries=RETRIES)
            for task in tasks
        ]
        for future in as_completed(futures):
            try:
                yield future.result()
            except Exception:  # lost for good (KilledWorker): its row says failed
                continue


def check_address(address: str) -> None:
    """Raise a one-line :class:`CoopCtrlError` unless ``address`` reads as a scheduler's
    (a sweep checks it before it writes anything)."""
    if not address.startswith(("tcp://", "tls://", "inproc://", "ws://")):
        raise CoopCtrlError(
            f"--scheduler must be an address such as tcp://127.0.0.1:8786, got {address!r}",
            key="scheduler",
            value=address,
        )


def _connect(client_class, address: str):
    """A client of the scheduler at ``address``, or a one-line error saying why not."""
    check_address(address)
    try:
        return client_class(address, timeout=20)
    except (OSError, TimeoutError) as error:
        raise CoopCtrlError(
            f"cannot reach the Dask scheduler at {address}: {error}", key="scheduler", value=address
        ) from None
