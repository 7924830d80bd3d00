"""Where sweep tasks run: a process pool on this machine, or Ray (here or on a cluster).

Both engines call ``core.experiments.sweep.run.run_task`` on each task in a worker and hand its row to
``on_result(task, row)`` in the calling process, in the order tasks finish; the caller
does all the writing. ``run_task`` turns a task's exception into an error row, so one
crash never stops the others. A worker process that dies outright (killed, out of
memory) breaks the local pool: the tasks in flight then run once more in a fresh pool
and are reported as failed if the pool breaks under them again; Ray retries the
task once and then reports it.

``local``: ``ProcessPoolExecutor`` with the spawn start method (no fork of a parent that
may hold threads or a pymunk space), ``workers`` processes, each task in one process;
BLAS and OpenMP are held to one thread per worker so workers do not fight over cores.

``ray``: ``import ray`` happens only here. With ``address`` it connects to that
cluster (``"auto"``, ``"ray://host:10001"`` or ``host:6379``); without one it starts
a local Ray with ``num_cpus=workers`` and shuts it down afterwards. A Ray already
started in this process is used as it is and left running. Each task asks for one CPU.
"""
from __future__ import annotations

import json
import logging
import multiprocessing as mp
import os
from collections import deque
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from core.experiments.sweep.tasks import Task, one_line, run_task

ENGINES = ("local", "ray")
_ONE_THREAD = {name: "1" for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def run_tasks(tasks: list[Task], on_result, engine: str = "local", workers: int | None = None,
              address: str | None = None) -> None:
    if engine == "local":
        if address:
            raise ValueError("--address is for --engine ray")
        run_local(tasks, on_result, workers or default_workers())
    elif engine == "ray":
        run_ray(tasks, on_result, workers, address)
    else:
        raise ValueError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")


def _died_row(task: Task, exc: BaseException) -> dict:
    return {"task_id": task.task_id, "experiment": task.experiment, "seed": task.seed, "status": "error",
            "error": one_line(f"worker died: {type(exc).__name__}: {exc}"),
            "config": json.dumps(task.config, sort_keys=True)}


# ------------------------------------------------------------------ local
def run_local(tasks: list[Task], on_result, workers: int) -> None:

    if workers < 1:
        raise ValueError("workers must be at least 1")
    queue = deque(tasks)
    retried: set[str] = set()
    saved = {k: os.environ.get(k) for k in _ONE_THREAD}
    os.environ.update(_ONE_THREAD)  # inherited by the spawned workers
    try:
        idle_pools = 0
        while queue:
            idle_pools += 1
            if idle_pools > 5:
                raise RuntimeError("the process pool broke five times in a row without finishing a task")
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))
            running: dict = {}
            broken = False
            try:
                while queue or running:
                    while queue and len(running) < 2 * workers and not broken:
                        task = queue.popleft()
                        try:
                            running[pool.submit(run_task, task)] = task
                        except BrokenProcessPool:  # a worker died before any future told us
                            queue.appendleft(task)
                            broken = True
                    if not running:
                        break
                    finished, _ = wait(running, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        task = running.pop(fut)
                        try:
                            row = fut.result()
                        except BrokenProcessPool as exc:
                            broken = True
                            if task.task_id not in retried:  # which task killed it is unknown: retry each once
                                retried.add(task.task_id)
                                queue.appendleft(task)
                                continue
                            row = _died_row(task, exc)
                        idle_pools = 0
                        on_result(task, row)
                    if broken and not running:
                        break  # a fresh pool for what is left
            finally:
                pool.shutdown(wait=not broken, cancel_futures=True)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


# ------------------------------------------------------------------ ray
def run_ray(tasks: list[Task], on_result, workers: int | None = None, address: str | None = None) -> None:
    try:
        import ray
    except ImportError:
        raise ValueError("--engine ray needs Ray: pip install 'lem-soccer[sweep]' (or 'ray>=2.9,<3')") from None

    started = False
    if ray.is_initialized():
        pass  # the caller's Ray (a test, a notebook): use it and leave it running
    elif address:
        ray.init(address=address, logging_level=logging.WARNING)
        started = True
    else:
        ray.init(num_cpus=workers or default_workers(), include_dashboard=False, logging_level=logging.WARNING)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=1)(run_task)
        slots = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        queue = deque(tasks)
        running: dict = {}
        while queue or running:
            while queue and len(running) < 2 * slots:
                task = queue.popleft()
                running[remote.remote(task)] = task
            ready, _ = ray.wait(list(running), num_returns=1)
            for ref in ready:
                task = running.pop(ref)
                try:
                    row = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - worker crash or lost node
                    row = _died_row(task, exc)
                on_result(task, row)
    finally:
        if started:
            ray.shutdown()
