"""Where tasks run: this process, a local process pool, or a Dask cluster.

Every choice is a ``concurrent.futures.Executor`` (or None for in-process), so a caller has one
code path: Dask's ``Client.get_executor()`` is such an executor. :func:`run_tasks` is the same
for all of them. It knows nothing of what a task does: it calls the function it is given,
``run(task, warn=..., on_frame=...)``, on picklable tasks that have an ``index`` (unique), a
``n_frames`` (progress) and a ``label`` (messages), and it asks the caller's hooks whether a task
may start (``admit``) and to clear what a killed attempt left (``discard``):

- a task that fails for a reason that may pass (a worker process killed, a lost Dask worker, an
  unexpected exception) is tried again, up to ``retries`` more times; a :class:`KittiPrepError`
  (bad data, bad config, no space) is deterministic and fails the build at once;
- a broken local pool (a worker died) is replaced and the unfinished tasks resubmitted;
- before a task is submitted, ``admit(task, running)`` may refuse it by raising (the build
  checks that its output folder has room for it and for the tasks still running).

The build (:mod:`kitti_prep.build.builder`) passes :func:`kitti_prep.build.tasks.run_task`, whose
shard is renamed into place atomically and which skips a task whose outputs already exist, so a
retried or resubmitted task never leaves two copies behind and never writes a finished shard again.

Fault hook (tests only): with ``KITTI_PREP_FAULT_KILL_WORKER="N:MARKER"`` in the environment,
the first task to reach its N-th decoded frame while the file MARKER does not exist yet creates
MARKER and SIGKILLs its own process: a worker dying mid-task, once per build.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import re
import signal
import sys
import weakref
from collections.abc import Callable, Iterator
from concurrent.futures import Executor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from kitti_prep.errors import ConfigError, KittiPrepError, TaskError

__all__ = ["FAULT_ENV", "check_not_reentered", "make_executor", "pool_context", "run_task_safely",
           "run_tasks"]

FAULT_ENV = "KITTI_PREP_FAULT_KILL_WORKER"
"""Environment variable of the worker-kill fault hook (``"N:MARKER"``, see the module doc)."""

SCHEDULER_TIMEOUT = "10s"
"""How long to wait for a Dask scheduler given by ``--scheduler``."""

_DASK_CLIENTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
"""The Dask client behind each executor that :func:`make_executor` yielded (for its size)."""

Run = Callable[..., Any]
"""A task function: ``run(task, warn=None, on_frame=None) -> result`` (picklable, module level)."""


# ------------------------------------------------------------------------------ errors
def _retryable(exc: BaseException) -> bool:
    """Whether trying again may help: not for our own errors, which are deterministic."""
    return not isinstance(exc, (KittiPrepError, KeyboardInterrupt, SystemExit, MemoryError))


def _describe(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    name = type(exc).__name__
    return f"{name}: {text[0]}" if text else name


# ------------------------------------------------------------------------------ one task
def _fault_hook() -> Callable[[], None] | None:
    """The worker-kill fault hook from :data:`FAULT_ENV`, or None (see the module doc)."""
    spec = os.environ.get(FAULT_ENV)
    if not spec:
        return None
    count, _, marker = spec.partition(":")
    if not (count.isdigit() and int(count) > 0 and marker):
        raise ConfigError(f"{FAULT_ENV} must be 'N:MARKER_PATH' with N >= 1, got {spec!r}")
    after = int(count)
    seen = [0]

    def on_frame() -> None:
        seen[0] += 1
        if seen[0] != after:
            return
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        os.kill(os.getpid(), signal.SIGKILL)

    return on_frame


def run_task_safely(run: Run, task: Any, attempt: int = 0,
                    warn: Callable[[str], None] | None = None,
                    on_frame: Callable[[], None] | None = None) -> Any:
    """Call ``run(task, warn=warn, on_frame=on_frame)`` with the fault hook in front (module doc).

    Args:
        run: the task function.
        task: its task.
        attempt: the try number (part of the call, so that Dask gives each try its own key).
        warn, on_frame: passed on to ``run``.

    Returns:
        What ``run`` returns.
    """
    del attempt
    hook = _fault_hook()
    if hook is not None:
        user = on_frame

        def on_frame() -> None:  # noqa: F811 - chain the fault hook in front
            hook()
            if user is not None:
                user()

    return run(task, warn=warn, on_frame=on_frame)


def _worker_init() -> None:
    """Pool worker start: one OpenCV thread, and die with the parent (Linux), so that a killed
    build leaves no orphan worker writing into the folder that its rerun uses."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
            parent = multiprocessing.parent_process()
            if parent is not None and os.getppid() != parent.pid:  # it died before prctl
                os._exit(1)
        except OSError:
            pass
    try:
        import cv2

        cv2.setNumThreads(1)
    except ImportError:
        pass


# ------------------------------------------------------------------------------ executors
def pool_context() -> multiprocessing.context.BaseContext:
    """The start method of the local pool's workers: ``fork`` where the platform has it safely
    (Linux), else ``spawn``.

    A forked worker starts from the caller's process as it is, so it never imports the caller's
    script again: ``build(..., workers=2)`` works at the top level of a script, without the
    ``if __name__ == "__main__":`` guard that ``spawn`` needs (there, :func:`check_not_reentered`
    says so in one line). macOS and Windows spawn (their system libraries are not fork-safe).
    """
    if sys.platform.startswith("linux"):
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")


def check_not_reentered(what: str) -> None:
    """Raise a ConfigError when ``what`` runs inside a spawned worker that is importing the
    caller's script (the script calls it at its top level, outside ``if __name__ ==
    "__main__":``), instead of letting it fight its parent for the output folder.

    Raises:
        ConfigError: naming ``what`` and the guard to add.
    """
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise ConfigError(f"{what} was called again by a worker process while it imported your "
                          "script: put the call under `if __name__ == \"__main__\":`")


@contextlib.contextmanager
def make_executor(kind: str = "local", workers: int = 1,
                  scheduler: str | None = None) -> Iterator[Executor | None]:
    """Yield the executor for ``kind`` (``"local"`` or ``"dask"``) and close it afterwards.

    ``local`` yields None: the build runs in process for 1 worker and starts its own
    process pool otherwise. ``dask`` connects to ``scheduler`` (``tcp://HOST:PORT``) or starts a
    local cluster of ``workers`` single-threaded worker processes; it yields
    ``client.get_executor(pure=False)``.

    Raises:
        ConfigError: unknown ``kind``, ``scheduler`` without dask, dask not installed, or a
            scheduler that cannot be reached.
    """
    if kind == "local":
        if scheduler:
            raise ConfigError("--scheduler needs --executor dask")
        yield None
        return
    if kind != "dask":
        raise ConfigError(f"unknown executor {kind!r}; choose local or dask")
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise ConfigError("--executor dask needs the [dask] extra: "
                          "pip install 'kitti-prep[dask]'") from None
    cluster = None
    if scheduler:
        if not re.fullmatch(r"(tcp|tls|inproc|ucx)://\S+", scheduler):
            raise ConfigError(f"--scheduler must look like tcp://HOST:PORT, got {scheduler!r}")
        try:
            client = Client(scheduler, timeout=SCHEDULER_TIMEOUT)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"cannot reach the Dask scheduler at {scheduler} ({_describe(exc)}); "
                              "is `dask scheduler` running there?") from None
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=40)
        client = Client(cluster)
    try:
        executor = client.get_executor(pure=False)
        _DASK_CLIENTS[executor] = client
        yield executor
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _slots(executor: Executor | None, workers: int) -> int:
    """How many tasks run at once: the thread count of the Dask client behind an executor of
    :func:`make_executor`, else ``workers``."""
    client = _DASK_CLIENTS.get(executor) if executor is not None else None
    if client is not None:
        try:
            return max(1, sum(client.nthreads().values()))
        except Exception:  # noqa: BLE001 - any failure: fall back to the option
            pass
    return max(1, workers)


# ------------------------------------------------------------------------------ run_tasks
class _Progress:
    """tqdm bar of frames (frames/s across all workers) with tasks done and retries."""

    def __init__(self, tasks: list, enabled: bool) -> None:
        from tqdm import tqdm

        self.total_tasks = len(tasks)
        self.done = 0
        self.retried = 0
        self.bar = tqdm(total=sum(t.n_frames for t in tasks), unit="frame", disable=not enabled,
                        smoothing=0.1, dynamic_ncols=True, file=sys.stderr)
        self._postfix()

    def _postfix(self) -> None:
        extra = {"tasks": f"{self.done}/{self.total_tasks}"}
        if self.retried:
            extra["retried"] = self.retried
        self.bar.set_postfix(extra, refresh=False)

    def frame(self) -> None:
        self.bar.update(1)

    def task_done(self, task: Any, frames_counted: int = 0) -> None:
        self.done += 1
        self.bar.update(max(0, task.n_frames - frames_counted))
        self._postfix()

    def retry(self) -> None:
        self.retried += 1
        self._postfix()

    def close(self) -> None:
        self.bar.close()


def _fail(task: Any, tries: int, exc: BaseException) -> TaskError:
    return TaskError(f"task {task.index} ({task.label}) failed after {tries} "
                     f"tr{'y' if tries == 1 else 'ies'}: {_describe(exc)}; run the same command "
                     "again to resume (add --retries N to try failed tasks again)")


@dataclass
class _Hooks:
    """The caller's say in :func:`run_tasks` (see there)."""

    warn: Callable[[str], None] | None = None
    admit: Callable[[Any, list], None] | None = None
    discard: Callable[[Any], None] | None = None
    on_remote_result: Callable[[Any], None] | None = None

    def check(self, task: Any, running: list) -> None:
        if self.admit is not None:
            self.admit(task, running)

    def clear(self, task: Any) -> None:
        if self.discard is not None:
            self.discard(task)


def run_tasks(tasks: list, run: Run, *, workers: int = 1, executor: cf.Executor | None = None,
              retries: int = 0, progress: bool = False,
              warn: Callable[[str], None] | None = None,
              admit: Callable[[Any, list], None] | None = None,
              discard: Callable[[Any], None] | None = None,
              on_remote_result: Callable[[Any], None] | None = None) -> list:
    """Run ``run`` on each task and return the results in task order.

    Args:
        tasks: picklable tasks with ``index``, ``n_frames`` and ``label`` (see the module doc).
        run: the task function, ``run(task, warn=None, on_frame=None) -> result``; module
            level, so that it pickles by name.
        workers: 1 runs in this process; more start a local process pool (started by
            :func:`pool_context`, one OpenCV thread each, killed with this process).
        executor: any ``concurrent.futures.Executor`` to use instead (e.g. Dask's).
        retries: how often a failed task is tried again (a crashed worker, a lost Dask worker,
            an unexpected exception); kitti-prep's own errors are not retried.
        progress: tqdm bar on stderr: frames, frames/s across the workers, tasks done, retries.
        warn: called with one line per retry; passed on to ``run`` in this process.
        admit: ``admit(task, running_tasks)`` before a task starts; it refuses by raising.
        discard: ``discard(task)`` removes what an attempt of ``task`` that did not finish
            left behind; called for every task at the end and for the unfinished ones when
            our own pool is gone.
        on_remote_result: called with each result that came back from another process (where
            ``warn`` could not be passed on), as it arrives.

    Returns:
        One result per task, in the order of ``tasks``.

    Raises:
        ConfigError: ``retries`` < 0 or ``workers`` < 1.
        TaskError: a task still failed after its retries.
        KittiPrepError: a task's own error (bad data, config, ``admit``'s refusal), at its
            first occurrence.
    """
    if not isinstance(retries, int) or retries < 0:
        raise ConfigError(f"retries must be an integer >= 0, got {retries!r}")
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    hooks = _Hooks(warn, admit, discard, on_remote_result)
    bar = _Progress(tasks, progress)
    try:
        if executor is None and workers == 1:
            results = _run_here(run, tasks, retries, bar, hooks)
        else:
            results = _run_pool(run, tasks, workers, executor, retries, bar, hooks)
    finally:
        bar.close()
    for task in tasks:  # what killed attempts left behind
        hooks.clear(task)
    return results


def _run_here(run: Run, tasks: list, retries: int, bar: _Progress, hooks: _Hooks) -> list:
    warn = hooks.warn
    results = []
    for task in tasks:
        tries = 0
        while True:
            hooks.check(task, [])
            counted = [0]

            def on_frame() -> None:
                counted[0] += 1
                bar.frame()

            tries += 1
            try:
                result = run_task_safely(run, task, tries - 1, warn=warn, on_frame=on_frame)
            except Exception as exc:  # noqa: BLE001 - sorted by _retryable
                if not _retryable(exc):
                    raise
                if tries > retries:
                    raise _fail(task, tries, exc) from exc
                bar.retry()
                bar.bar.update(-counted[0])
                if warn:
                    warn(f"task {task.index} failed ({_describe(exc)}); trying again")
                continue
            bar.task_done(task, counted[0])
            results.append(result)
            break
    return results


def _run_pool(run: Run, tasks: list, workers: int, executor: Executor | None, retries: int,
              bar: _Progress, hooks: _Hooks) -> list:
    warn = hooks.warn
    own = executor is None
    pool: Executor | None = executor
    others = {p.pid for p in multiprocessing.active_children()}  # not our pool's workers

    def new_pool() -> Executor:
        return cf.ProcessPoolExecutor(max_workers=workers, initializer=_worker_init,
                                      mp_context=pool_context())

    window = 2 * _slots(executor, workers)
    queue = collections.deque(tasks)
    tries = {t.index: 0 for t in tasks}
    running: dict[cf.Future, Any] = {}
    done: dict[int, Any] = {}
    try:
        while queue or running:
            if pool is None:
                pool = new_pool()
            while queue and len(running) < window:
                task = queue.popleft()
                hooks.check(task, list({t.index: t for t in running.values()}.values()))
                tries[task.index] += 1
                running[pool.submit(run_task_safely, run, task, tries[task.index] - 1)] = task
            finished, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
            broken = False
            for fut in finished:
                task = running.pop(fut)
                try:
                    result = fut.result()
                except Exception as exc:  # noqa: BLE001 - sorted by _retryable
                    if not _retryable(exc):
                        raise
                    if isinstance(exc, BrokenProcessPool):
                        broken = True
                    if tries[task.index] > retries:
                        raise _fail(task, tries[task.index], exc) from exc
                    bar.retry()
                    if warn:
                        warn(f"task {task.index} failed ({_describe(exc)}); trying again")
                    queue.appendleft(task)
                    continue
                done[task.index] = result
                bar.task_done(task)
                if hooks.on_remote_result is not None:
                    hooks.on_remote_result(result)
            if broken and own:
                # every future of a broken pool fails: put the rest back and start a new pool
                for fut, task in list(running.items()):
                    if not fut.done() or fut.exception() is not None:
                        running.pop(fut)
                        queue.appendleft(task)
                    else:
                        running.pop(fut)
                        done[task.index] = fut.result()
                        bar.task_done(task)
                pool.shutdown(wait=True, cancel_futures=True)
                pool = None
        return [done[t.index] for t in tasks]
    except BaseException as exc:
        if own and pool is not None and not isinstance(exc, Exception):
            _kill_workers(others)  # Ctrl-C: do not wait for the running tasks to finish
        raise
    finally:
        for fut in running:
            fut.cancel()
        if own:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
            # our workers are gone: drop the temporaries of tasks they did not finish (a broken
            # pool terminates its other workers mid-write); finished shards stay for the rerun
            for task in tasks:
                if task.index not in done:
                    hooks.clear(task)


def _kill_workers(others: set[int]) -> None:
    """SIGKILL the worker processes of our own local pool (on Ctrl-C): the children of this
    process (``multiprocessing.active_children()``) started since the pool's run began, i.e.
    all but the process ids in ``others``."""
    for proc in multiprocessing.active_children():
        if proc.pid in others:
            continue
        try:
            proc.kill()
        except (OSError, ValueError, AttributeError):
            pass
