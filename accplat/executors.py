"""Where a sweep's kernel batches run: in this process on the local cores (the default, no server), or on a
`dask.distributed` cluster when one machine is not enough.

Runners call `run_batch` below instead of `simulate.run_batch`; `use(executor)` picks the executor for the
duration of a run. A batch sent to Dask is cut into chunks of independent runs, each chunk runs the same
kernel on a worker (retried by Dask if its worker dies), and the chunks are put back in order, so the result
is bit-identical to the in-process one whatever the chunking.
"""

from __future__ import annotations

import contextlib
import contextvars
from typing import Callable

import numpy as np

from . import simulate
from .config import ConfigError

_current: contextvars.ContextVar = contextvars.ContextVar("accplat_executor", default=None)
_between_calls: contextvars.ContextVar = contextvars.ContextVar("accplat_between_calls", default=None)


def run_batch(platoons, a_lead, num, stop_at_collision: bool = False) -> dict:
    """Run one batch on the executor in use (in-process unless `use` set another)."""
    ex = _current.get()
    if ex is None:
        return simulate.run_batch(platoons, a_lead, num, stop_at_collision=stop_at_collision,
                                  between_calls=_between_calls.get())
    return ex.run_batch(platoons, a_lead, num, stop_at_collision)


def run_batches(batches: list, stop_at_collision: bool = False, on_done: Callable[[int], None] | None = None
                ) -> list[dict]:
    """Run independent batches, each (platoons, a_lead, num), and return their results in order.

    In-process, several batches run at once, each in a thread of its own (the kernel's compiled loops release
    the GIL), up to the kernel's thread count, longest first: a sweep of several small batches (a ring map's ring
    sizes, each one lanes chunk) then keeps every core busy, where one batch after another would leave a core
    idle. Each batch is computed as it would be alone, so the results are the same bits. On another executor
    (Dask), one after another: it spreads each batch itself. `on_done(i)` is called, in this thread, as batch i
    finishes (progress)."""
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

    import numba

    results: list = [None] * len(batches)
    threads = min(len(batches), numba.get_num_threads())
    if _current.get() is not None or threads <= 1:
        for i, (platoons, a_lead, num) in enumerate(batches):
            results[i] = run_batch(platoons, a_lead, num, stop_at_collision)
            if on_done is not None:
                on_done(i)
        return results
    work = [len(platoons) * platoons[0].H0.size * np.asarray(a_lead).size for platoons, a_lead, _ in batches]
    with ThreadPoolExecutor(threads, thread_name_prefix="accplat-batches") as pool:
        # each batch in a copy of this context, so that it sees the executor in use and the Ctrl-C check
        pending = {pool.submit(contextvars.copy_context().run, run_batch, *batches[i], stop_at_collision): i
                   for i in sorted(range(len(batches)), key=lambda i: -work[i])}
        try:
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    i = pending.pop(future)
                    results[i] = future.result()
                    if on_done is not None:
                        on_done(i)
        finally:
            for future in pending:
                future.cancel()
    return results


@contextlib.contextmanager
def checking(check: Callable[[], None]):
    """Call `check` between the kernel calls of every in-process batch within the block (the CLI's Ctrl-C
    check: it raises KeyboardInterrupt within about a second of a Ctrl-C, whatever swallowed the first one)."""
    token = _between_calls.set(check)
    try:
        yield
    finally:
        _between_calls.reset(token)


@contextlib.contextmanager
def use(executor):
    """Run batches on `executor` within the block."""
    token = _current.set(executor)
    try:
        yield executor
    finally:
        _current.reset(token)


def _concat(parts: list[dict]) -> dict:
    """Join per-chunk result dicts in order."""
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}


class DaskExecutor:
    """Send kernel batches to a dask.distributed cluster, in chunks of `chunk` runs, with `retries` retries
    per chunk (a worker that dies mid-chunk costs a rerun of that chunk, not the sweep)."""

    def __init__(self, client, chunk: int = 256, retries: int = 3, on_chunk: Callable[[int, int], None] | None = None):
        """A client, the chunk size, retries per chunk and a per-chunk callback."""
        self.client = client
        self.chunk = chunk
        self.retries = retries
        self.on_chunk = on_chunk or (lambda done, total: None)

    def run_batch(self, platoons, a_lead, num, stop_at_collision):
        """Send the chunks, gather them in order; a failure cancels the rest and is one ConfigError."""
        from distributed import as_completed

        pieces = [platoons[i:i + self.chunk] for i in range(0, len(platoons), self.chunk)]
        lead = self.client.scatter(np.asarray(a_lead), broadcast=True, hash=False)  # own key per batch
        futures = [self.client.submit(simulate.run_batch, piece, lead, num, stop_at_collision, pure=False,
                                      retries=self.retries) for piece in pieces]
        index = {f.key: i for i, f in enumerate(futures)}
        results: list = [None] * len(futures)
        try:
            for done, future in enumerate(as_completed(futures), start=1):
                results[index[future.key]] = future.result()
                self.on_chunk(done, len(futures))
        except Exception as e:  # noqa: BLE001 - any worker-side failure ends the sweep with one clear line
            for f in futures:
                f.cancel()
            raise ConfigError(f"the Dask cluster could not finish the sweep ({type(e).__name__}: {e}); "
                              "nothing was written") from None
        return _concat(results)


@contextlib.contextmanager
def dask_cluster(address: str, **kwargs):
    """A client for `address` ('local' starts a LocalCluster of worker processes on this machine)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ConfigError("--scheduler needs dask.distributed: pip install 'accplat[dask]'") from None
    cluster = None
    try:
        if address == "local":
            cluster = LocalCluster(n_workers=kwargs.pop("n_workers", 2), threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
        else:
            client = Client(address, timeout=kwargs.pop("timeout", 10))
    except (OSError, ValueError, TypeError) as e:
        raise ConfigError(f"--scheduler {address!r}: cannot connect ({e})") from None
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
