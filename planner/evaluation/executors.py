"""Executors for sweeps: run pure jobs serially, in local processes, or on a Ray cluster.

A job is ``fn(item) -> result`` where ``item`` is a small spec (a case, a seed, a pair) and the
worker rebuilds everything big (worlds, lattices) from it, so nothing large crosses process
boundaries. Results come back in item order whatever the order they finish in, so every
backend gives exactly the serial run's output. Each worker uses one torch and one numba
thread: parallelism comes from the workers.
"""

from __future__ import annotations

import os
import sys
from typing import Any, Callable, Optional, Sequence

from planner.errors import MicrobotError

BACKENDS = ("serial", "process", "ray")


class JobError(RuntimeError):
    """A job failed in a worker; the message names the job."""


def _worker_init() -> None:
    # The variable sizes numba's pool only if it reaches the process before numba loads. Where
    # numba is loaded already (a spawned worker re-imports the parent's main module, the CLI;
    # unpickling a Ray job imports the planner) it must stay as numba read it: numba re-reads
    # its environment at every compile and refuses a pool size that changed after launch. The
    # live pool is masked down to one thread instead.
    if "numba" not in sys.modules:
        os.environ["NUMBA_NUM_THREADS"] = "1"
    import numba

    from planner.util.threads import one_torch_thread

    numba.set_num_threads(1)
    one_torch_thread()


def _call(fn: Callable, item: Any) -> Any:
    _worker_init()
    return fn(item)


def run_jobs(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    backend: str = "serial",
    workers: Optional[int] = None,
    ray_address: Optional[str] = None,
    name: Callable[[Any], str] = str,
    on_result: Optional[Callable[[Any], None]] = None,
) -> list:
    """Results of ``fn`` over ``items``, in item order.

    Parameters
    ----------
    fn : callable
        A picklable, pure function of one item.
    items : sequence
    backend : {'serial', 'process', 'ray'}
    workers : int, optional
        Worker processes (process, and a locally started Ray); default: the CPU count.
    ray_address : str, optional
        Join this Ray cluster (else ``RAY_ADDRESS``, else start a local one, shut down after).
    name : callable
        Names an item in error messages.
    on_result : callable, optional
        Called with each result as it arrives (progress bars).

    Raises
    ------
    JobError
        When a job raises or its worker dies; the message names the job.
    """
    items = list(items)
    if backend not in BACKENDS:
        raise MicrobotError(f"--backend: expected one of {', '.join(BACKENDS)} (got {backend!r})")
    if backend == "serial":
        out = []
        for item in items:
            try:
                result = fn(item)
            except MicrobotError:
                raise
            except Exception as exc:
                raise JobError(f"job {name(item)} failed: {type(exc).__name__}: {exc}") from exc
            out.append(result)
            if on_result:
                on_result(result)
        return out
    if backend == "process":
        return _run_processes(fn, items, workers or os.cpu_count() or 1, name, on_result)
    return _run_ray(fn, items, workers, ray_address, name, on_result)


def _run_processes(fn, items, workers, name, on_result) -> list:
    results: list = [None] * len(items)
    broken = _pool_pass(fn, items, range(len(items)), workers, name, on_result, results)
    # A worker died and took its pool down: every unfinished job failed with it. Retry those
    # one at a time in a fresh single-worker pool, which also tells which job kills workers.
    for i in broken:
        if _pool_pass(fn, items, [i], 1, name, on_result, results):
            raise JobError(f"job {name(items[i])} failed: its worker process died (twice)")
    return results


def _pool_pass(fn, items, indices, workers, name, on_result, results) -> list:
    """Run ``items[indices]`` in one pool; fill ``results``; return the indices lost to a
    dead worker."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    lost = []
    # spawn, not fork: a forked child would inherit numba's and torch's thread pools.
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                             initializer=_worker_init) as pool:
        futures = {pool.submit(fn, items[i]): i for i in indices}
        for fut in as_completed(futures):
            i = futures[fut]
            try:
                results[i] = fut.result()
            except BrokenProcessPool:
                lost.append(i)
                continue
            except MicrobotError:
                raise
            except Exception as exc:
                raise JobError(f"job {name(items[i])} failed: {type(exc).__name__}: "
                               f"{exc}") from exc
            if on_result:
                on_result(results[i])
    return sorted(lost)


def _run_ray(fn, items, workers, address, name, on_result) -> list:
    try:
        import ray
    except ImportError:
        raise MicrobotError(
            "--backend ray: Ray is not installed; pip install 'microbot[ray]'") from None
    address = address or os.environ.get("RAY_ADDRESS")
    started = False
    if not ray.is_initialized():
        kwargs: dict = {"include_dashboard": False, "log_to_driver": False,
                        "configure_logging": False}
        if address:
            ray.init(address=address, **kwargs)
        else:
            ray.init(num_cpus=workers or os.cpu_count() or 1, **kwargs)
            started = True
    try:
        # max_retries: a worker that dies (node lost, OOM-killed) is retried, then reported.
        remote = ray.remote(num_cpus=1, max_retries=2)(_call)
        refs = [remote.remote(fn, item) for item in items]
        index = {ref.hex(): i for i, ref in enumerate(refs)}
        results: list = [None] * len(items)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            i = index[done[0].hex()]
            try:
                results[i] = ray.get(done[0])
            except ray.exceptions.RayTaskError as exc:
                cause = exc.cause if hasattr(exc, "cause") else exc
                if isinstance(cause, MicrobotError):
                    raise cause from None
                raise JobError(f"job {name(items[i])} failed: {type(cause).__name__}: "
                               f"{cause}") from None
            except ray.exceptions.RayError as exc:
                raise JobError(f"job {name(items[i])} failed: {type(exc).__name__}: "
                               f"{str(exc).splitlines()[0]}") from None
            if on_result:
                on_result(results[i])
        return results
    finally:
        if started:
            ray.shutdown()
