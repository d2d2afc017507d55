"""Where a generation's population is evaluated: this process, local worker processes, or a Dask
cluster. Each splits the population into contiguous chunks, runs
:func:`hil.tune.evaluate.evaluate_chunk` on each and returns the results in population order,
so the search sees the same numbers whichever runs them.

A Dask worker imports ``hil`` and reads the robot, trajectory and (for a map-reading law) fuzzy
map files itself: the cluster's workers need this package installed and the config files at the
paths the spec names (a shared checkout), as a local process does.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

from hil.tune.evaluate import EvalSpec, evaluate_chunk

#: How long to wait for a Dask scheduler to answer [s].
DASK_CONNECT_TIMEOUT_S = 10.0


class ExecutorError(RuntimeError):
    """The executor cannot run (no scheduler at the address, workers gone)."""


class Executor(Protocol):
    """Evaluates a population; see the module docstring."""

    #: Shown in the output: ``in-process``, ``processes:N``, ``dask:ADDRESS (N workers)``.
    name: str

    def evaluate(self, spec: EvalSpec, candidates: list[list[float]]) -> list[dict[str, Any]]:
        """One result per candidate, in order."""
        ...

    def close(self) -> None:
        """Release workers and connections."""
        ...


def chunks(candidates: list[list[float]], count: int) -> list[list[list[float]]]:
    """``candidates`` in at most ``count`` contiguous chunks of near-equal size (none empty)."""
    if not candidates:
        return []
    size = math.ceil(len(candidates) / max(1, count))
    return [candidates[i : i + size] for i in range(0, len(candidates), size)]


class InProcess:
    """The whole population as one chunk, in this process (one vectorised batch when the batch
    simulator is in the tree)."""

    name = "in-process"

    def evaluate(self, spec: EvalSpec, candidates: list[list[float]]) -> list[dict[str, Any]]:
        """See :class:`Executor`."""
        return evaluate_chunk(spec, candidates)

    def close(self) -> None:
        """Nothing to release."""


class LocalProcesses:
    """``workers`` local processes (spawned: no state of this process is inherited), one chunk each.

    Parameters
    ----------
    workers
        Number of processes.
    """

    def __init__(self, workers: int) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.workers = workers
        self.name = f"processes:{workers}"
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))

    def evaluate(self, spec: EvalSpec, candidates: list[list[float]]) -> list[dict[str, Any]]:
        """See :class:`Executor`."""
        parts = chunks(candidates, self.workers)
        futures = [self._pool.submit(evaluate_chunk, spec, part) for part in parts]
        return [result for future in futures for result in future.result()]

    def close(self) -> None:
        """Stop the processes."""
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskCluster:
    """A Dask distributed cluster at ``address`` (``tcp://HOST:PORT``); one chunk per worker.

    Parameters
    ----------
    address
        The scheduler's address.

    Raises
    ------
    ExecutorError
        When no scheduler answers within :data:`DASK_CONNECT_TIMEOUT_S`, or it has no workers.
    """

    def __init__(self, address: str) -> None:
        import distributed

        client: Any = distributed  # distributed is untyped: Any to mypy
        try:
            self._client: Any = client.Client(address, timeout=DASK_CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, TimeoutError) as error:
            raise ExecutorError(f"--dask {address}: no Dask scheduler answers ({error})") from None
        self.address = address
        self._shared: tuple[EvalSpec, Any] | None = None
        workers = self.worker_count()
        if workers == 0:
            self._client.close()
            raise ExecutorError(f"--dask {address}: the scheduler has no workers")
        self.name = f"dask:{address} ({workers} workers)"

    def worker_count(self) -> int:
        """Workers the scheduler knows now."""
        return len(self._client.scheduler_info().get("workers", {}))

    def evaluate(self, spec: EvalSpec, candidates: list[list[float]]) -> list[dict[str, Any]]:
        """See :class:`Executor`. The spec is sent once (scattered) and shared by the chunks."""
        parts = chunks(candidates, max(1, self.worker_count()))
        if self._shared is None or self._shared[0] is not spec:
            [future] = self._client.scatter([spec], broadcast=True, hash=False)
            self._shared = (spec, future)
        shared = self._shared[1]
        futures = [self._client.submit(evaluate_chunk, shared, part, pure=False) for part in parts]
        gathered: list[list[dict[str, Any]]] = self._client.gather(futures)
        return [result for part in gathered for result in part]

    def close(self) -> None:
        """Disconnect (the cluster stays up)."""
        self._client.close()


def make_executor(workers: int, dask_address: str | None) -> Executor:
    """The executor the command line asks for."""
    if dask_address:
        return DaskCluster(dask_address)
    if workers > 1:
        return LocalProcesses(workers)
    return InProcess()
