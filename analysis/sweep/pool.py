"""Independent tasks on dask.distributed, results in the order they finish: the one pool of railhunt.

:class:`TaskPool` is what :func:`railhunt.analysis.sweep.run_sweep` (one task per grid point)
and :func:`railhunt.analysis.paper.reproduce.reproduce` (one task per part of a section) run
on.  Tasks go to a ``LocalCluster`` of this machine (worker processes with one thread each)
by default, to an existing cluster given by its scheduler address, or to a client the caller
owns.  With ``inline=True`` and one worker they run in this process, one after another in
priority order, through the same calls: the serial run, with the same results and no
cluster to start.

Ctrl-C: the local cluster's workers are started with SIGINT ignored, so only this process
sees the signal; leaving the ``with`` block (also by KeyboardInterrupt) cancels the tasks
that have not finished and closes a cluster the pool started.
"""
from __future__ import annotations

import heapq
import itertools
import os
import re
from typing import Any, Callable, Iterator, Mapping

from railhunt.model.errors import InputError

__all__ = ["TaskPool", "InputFailed", "one_line_error", "worker_env"]

_ADDRESS = re.compile(r"^[a-z]+://\S+$")


def one_line_error(err: BaseException) -> str:
    """``Type: first line``; when the first line only announces more (ends with ':', as CasADi's
    ``Error in Function::call ... function.cpp:1466:`` does), the last line, which holds the cause."""
    text = [ln.strip() for ln in str(err).strip().splitlines() if ln.strip()]
    msg = f"{type(err).__name__}: {text[0]}" if text else type(err).__name__
    if len(text) > 1 and text[0].endswith(":"):
        cause = re.sub(r"^\S*\.(cpp|hpp):\d+:\s*", "", text[-1])  # C++ source locations mean nothing to users
        msg = f"{type(err).__name__}: {cause}"
    return msg if len(msg) <= 500 else msg[:497] + "..."


def worker_env() -> dict[str, str]:
    """Environment of the local workers: matplotlib without a display, and the disk caches shared.

    The contact-table disk cache is on only when ``$RAILHUNT_CACHE`` is set; unless the user set
    it, the workers get the folder that already holds the compiled code and the serialised
    vehicles (``default_cache_dir()`` is ``<that folder>/compiled``), so a table built by one
    worker, or by an earlier run, is loaded by the others instead of built again.
    """
    from railhunt.model.codegen import default_cache_dir

    env = {"MPLBACKEND": "Agg"}
    if not os.environ.get("RAILHUNT_CACHE"):
        env["RAILHUNT_CACHE"] = str(default_cache_dir().parent)
    return env


def _local_client(n_workers: int, env: Mapping[str, str] | None):
    """(client, cluster) of a new LocalCluster: ``n_workers`` processes with one thread each, ``worker_env()``
    plus ``env`` in their environment."""
    import logging
    import signal
    import threading

    from distributed import Client, LocalCluster

    # processes, one thread each: CasADi and the contact cache are per process, and the GIL
    # would serialise threads anyway
    # loopback only; no dashboard, and the scheduler's small HTTP server on a free port rather
    # than 8787, which a user's own cluster may hold
    # Ctrl-C goes to the whole process group: workers spawned while SIGINT is ignored inherit
    # that, so only this process sees it and closes the cluster cleanly (no worker tracebacks)
    main_thread = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main_thread else None
    try:
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                               silence_logs=logging.ERROR, env={**worker_env(), **(env or {})})
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, old)
    try:
        return Client(cluster), cluster
    except BaseException:
        cluster.close()
        raise


def _after(fn: Callable[..., Any], args: tuple, n_inputs: int, *done: Any) -> Any:
    """Call ``fn(*args, *inputs)``: the first ``n_inputs`` of ``done`` are the results of the task's ``inputs``,
    the rest those of the tasks it only waits for (unused)."""
    return fn(*args, *done[:n_inputs])


class InputFailed(RuntimeError):
    """A task's input task raised (or never ran), so the task itself cannot run."""


class TaskPool:
    """Run tasks on dask.distributed (or inline) and yield their results as they finish.

    Parameters
    ----------
    client : distributed.Client, optional
        Use this client (left open); otherwise one is made from ``scheduler`` / ``n_workers``.
    scheduler : str, optional
        Address ``tcp://HOST:PORT`` of a running dask scheduler.  Default: a LocalCluster.
    n_workers : int, optional
        Worker processes of the LocalCluster (default: CPU count), >= 1.
    inline : bool
        With one local worker, run the tasks in this process instead of starting a cluster.
    env : mapping, optional
        Environment variables of the LocalCluster's worker processes (besides :func:`worker_env`).
    name : str
        Prefix of the dask task keys.

    Use ``with TaskPool(...) as pool:``, :meth:`submit` tasks (also while iterating), and
    iterate ``for tag, value, error in pool``: ``error`` is None or the exception that kept the
    task from returning (e.g. its worker died); an exception raised by the task itself is one
    too.  KeyboardInterrupt is never caught.
    """

    def __init__(self, *, client: Any = None, scheduler: str | None = None, n_workers: int | None = None,
                 inline: bool = False, env: Mapping[str, str] | None = None, name: str = "railhunt") -> None:
        if client is None and scheduler is None and n_workers is not None and n_workers < 1:
            raise InputError("--workers", str(n_workers), "expected an integer >= 1")
        if scheduler is not None and not _ADDRESS.match(scheduler):
            raise InputError("--scheduler", scheduler, "expected a scheduler address such as tcp://HOST:PORT")
        self.n_workers = n_workers if n_workers is not None else (os.cpu_count() or 1)
        self.inline = inline and client is None and scheduler is None and self.n_workers == 1
        self._given, self._scheduler, self._env, self._name = client, scheduler, env, name
        self._client = self._cluster = self._completed = None
        self._token = os.urandom(6).hex()  # a fresh token per pool: a rerun must not meet tasks of a cancelled one
        self._order = itertools.count()
        self._queue: list[tuple] = []  # inline: (-priority, n, tag, fn, args, inputs)
        self._futures: dict[str, Any] = {}       # dask key -> future
        self._tags: dict[str, str] = {}          # dask key -> tag
        self._by_tag: dict[str, Any] = {}        # tag -> future (for ``after`` and ``inputs``)
        self._submitted: set[str] = set()        # every tag submitted so far
        self._inline_results: dict[str, tuple[Any, BaseException | None]] = {}  # inline: tag -> (value, error)

    def __enter__(self) -> "TaskPool":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @property
    def client(self) -> Any:
        """The dask client (started on first use; None inline)."""
        if self.inline:
            return None
        if self._client is None:
            if self._given is not None:
                self._client = self._given
            elif self._scheduler is not None:
                from distributed import Client

                try:
                    self._client = Client(self._scheduler, timeout="20s")
                except (OSError, TimeoutError) as err:
                    raise InputError("--scheduler", self._scheduler, f"cannot connect ({one_line_error(err)})") from None
            else:
                self._client, self._cluster = _local_client(self.n_workers, self._env)
        return self._client

    def submit(self, tag: str, fn: Callable[..., Any], *args: Any, priority: int = 0,
               after: tuple[str, ...] = (), inputs: tuple[str, ...] = ()) -> None:
        """Queue ``fn(*args)`` under ``tag`` (unique); ``fn`` and ``args`` must pickle (module-level function).

        priority : higher first (among tasks that can start); ties in submission order.
        after : tags of tasks submitted before that must finish first.
        inputs : tags of tasks submitted before whose results are appended to ``args``, in this
            order (the task waits for them; on a cluster the results go from worker to worker).
            If one of them raised, the task is reported with that error, not run.
        """
        unknown = [t for t in (*inputs, *after) if t not in self._submitted]
        if unknown:
            raise ValueError(f"task {tag!r} waits for tasks never submitted: {', '.join(unknown)}")
        self._submitted.add(tag)
        if self.inline:  # the queue's order already puts earlier submissions first
            heapq.heappush(self._queue, (-priority, next(self._order), tag, fn, args, tuple(inputs)))
            return
        from distributed import as_completed

        waits = [self._by_tag[t] for t in (*inputs, *after)]
        fut = self.client.submit(_after, fn, args, len(inputs), *waits, key=f"{self._name}-{tag}-{self._token}",
                                 pure=False, priority=priority)
        self._futures[fut.key], self._tags[fut.key], self._by_tag[tag] = fut, tag, fut
        if self._completed is None:
            self._completed = as_completed([fut])
        else:
            self._completed.add(fut)

    def __iter__(self) -> Iterator[tuple[str, Any, BaseException | None]]:
        if self.inline:
            while self._queue:
                tag, fn, args, inputs = self._next_inline()
                failed = [t for t in inputs if self._inline_results[t][1] is not None]
                if failed:
                    err: BaseException = InputFailed(f"input task {failed[0]!r} failed: "
                                                     f"{one_line_error(self._inline_results[failed[0]][1])}")
                    value = None
                else:
                    try:
                        value, err = fn(*args, *(self._inline_results[t][0] for t in inputs)), None
                    except Exception as raised:  # as a worker reports it: the caller decides
                        value, err = None, raised
                self._inline_results[tag] = (value, err)
                yield tag, value, err
            return
        while self._completed is not None and not self._completed.is_empty():
            fut = next(self._completed)
            tag = self._tags[fut.key]
            try:
                value = fut.result()
            except Exception as err:  # the task raised, or could not run (e.g. its worker died)
                yield tag, None, err
            else:
                yield tag, value, None

    def _next_inline(self) -> tuple[str, Callable[..., Any], tuple, tuple[str, ...]]:
        """Pop the first queued task (by priority, then submission) whose inputs have all finished."""
        held = []
        try:
            while True:
                entry = heapq.heappop(self._queue)
                if all(t in self._inline_results for t in entry[5]):
                    return entry[2], entry[3], entry[4], entry[5]
                held.append(entry)
        finally:
            for entry in held:
                heapq.heappush(self._queue, entry)

    def close(self) -> None:
        """Cancel the tasks not finished; close the client and cluster this pool started."""
        self._queue.clear()
        try:
            pending = [f for f in self._futures.values() if not f.done()]
            if pending and self._client is not None:
                self._client.cancel(pending)
        finally:
            if self._client is not None and self._given is None:
                self._client.close()
            if self._cluster is not None:
                self._cluster.close()
            self._client = self._cluster = None
