"""Where the experiment's chains run: worker processes on this machine, or Ray tasks.

Both backends have the same operations (``start``, ``submit``, ``wait``, ``result``, ``cancel``,
``close``), and ``run_chains`` drives either: it submits the chains, collects their rows as they
finish, retries a failed chain once (a fresh start of the whole chain: its sessions depend on each
other through the model), reports a chain that fails twice instead of dropping it, lets the plan
add chains that depend on finished ones (the equal-lag low-pass needs ``full``'s lag), and on Ctrl-C
cancels what is queued and stops what is running before it re-raises.

``start`` readies the workers before the first chain, the same way on both backends: each worker
holds the session code and the numba kernels (``preload``) before it runs a chain. The process
backend preloads in the parent and forks its workers from it; a Ray worker is a fresh interpreter,
so ``RayBackend.start`` runs one warm-up task per CPU that preloads in its worker (Ray keeps a job's
workers for its later tasks). So the time from the first chain submitted to the last one back is the
part that scales with workers on either backend, and the start-up is measured apart (``run.json``'s
``startup_s`` and ``chains_s``).

The workers also run at the same priority on both backends. Ray raises its workers' niceness by 15
over its own daemons' (its ``worker_niceness``, so that the daemons are never starved on a busy
node), while a process-backend worker keeps the command's niceness. With the workers taking every
core, any other process that wants a core (Ray's daemons, the driver, a benchmark's sampler) would
take it from a Ray worker first, and never from a process-backend one; a local Ray is therefore
started with ``worker_niceness = 0``. A cluster that the run joins keeps its own setting. ``start``
reads the niceness the workers ran their warm-up at (``worker_niceness``; ``run.json`` keeps it).

Ray is optional (``pip install 'pacavatar[ray]'``): it is imported only by ``RayBackend``.
"""

from __future__ import annotations

import importlib
import logging
import multiprocessing
import os
import shutil
import signal
import socket
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable, Iterable
from concurrent import futures as cf
from dataclasses import dataclass
from typing import Any

from pacavatar.experiment.chain import Chain, ExperimentError

__all__ = ["ChainFailure", "ProcessBackend", "RayBackend", "make_backend", "one_line", "preload", "run_chains"]

log = logging.getLogger(__name__)
ChainFn = Callable[[Chain], list[dict[str, Any]]]


@dataclass(frozen=True)
class ChainFailure:
    chain: Chain
    attempts: int
    error: str


def one_line(exc: BaseException) -> str:
    """The exception as one line: its type and the first line of its message (Ray's wrapper
    exceptions are unwrapped to the task's own exception)."""
    cause = getattr(exc, "cause", None)
    if isinstance(cause, BaseException) and cause is not exc:
        exc = cause
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


# what a session imports (run_chain imports them lazily)
_SESSION_MODULES = (
    "pacavatar.experiment.chain",
    "pacavatar.nodes.session",
    "pacavatar.nodes.cognition",
    "pacavatar.perceive.slam.slam",
    "pacavatar.devices.gaze.sim",
    "pacavatar.nodes.model_store",
)


def preload() -> None:
    """Import what a session uses and, when every kernel of ``jit_kernels.json`` is in numba's
    cache, load them (about 1.9 s and 0.45 s of CPU here; a first session pays the second as
    ~0.85 s when it calls them). With a cold cache nothing is compiled here: the session's own
    parallel warm-up (``pacavatar.jit``) compiles what it needs."""
    for name in _SESSION_MODULES:
        importlib.import_module(name)  # a worker without the project fails here (RayBackend.start says so)
    from pacavatar import jit

    entries = jit.load_kernel_list()
    if entries and not jit.cold_kernels(entries):
        jit.compile_kernels(entries, skip_cached=False)  # all cached: this loads them


# Ray's configuration of a local Ray started by the run (``ray.init(_system_config=...)``): its
# workers at the niceness of the process backend's (module docstring)
LOCAL_RAY_SYSTEM_CONFIG: dict[str, Any] = {"worker_niceness": 0}


def _warm_worker() -> tuple[int, int]:
    preload()
    return os.getpid(), os.nice(0)


def _nothing() -> tuple[int, int]:
    return os.getpid(), os.nice(0)


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group; the parent decides and stops the workers itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class ProcessBackend:
    """A pool of worker processes on this machine (forked, so they share the parent's imports)."""

    name = "process"

    def __init__(self, workers: int) -> None:
        self.workers = max(1, int(workers))
        self._pool: cf.ProcessPoolExecutor | None = None
        self.worker_niceness: list[int] = []  # the distinct niceness values of the workers, read by ``start``

    def _ensure(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            ctx = multiprocessing.get_context("fork") if sys.platform.startswith("linux") else None
            self._pool = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=_ignore_sigint)
        return self._pool

    def start(self) -> None:
        """Preload here, then fork the workers (they share what the parent imported and loaded)."""
        try:
            preload()
            pool = self._ensure()
            started = [pool.submit(_nothing) for _ in range(self.workers)]
            self.worker_niceness = sorted({f.result()[1] for f in started})
        except BaseException:
            self.cancel([])
            raise

    def submit(self, fn: ChainFn, chain: Chain) -> cf.Future:
        return self._ensure().submit(fn, chain)

    def wait(self, handles: list[cf.Future], timeout_s: float) -> list[cf.Future]:
        done, _ = cf.wait(handles, timeout=timeout_s, return_when=cf.FIRST_COMPLETED)
        return list(done)

    def result(self, handle: cf.Future) -> list[dict[str, Any]]:
        try:
            return handle.result()
        except cf.process.BrokenProcessPool:
            # a worker died (killed, out of memory): every chain in flight failed with it; the next
            # submit starts a new pool
            if self._pool is not None:
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
            raise

    def cancel(self, handles: Iterable[cf.Future]) -> None:
        for h in handles:
            h.cancel()
        if self._pool is not None:
            procs = list(getattr(self._pool, "_processes", {}).values())  # the executor has no public terminate
            for p in procs:
                p.terminate()
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def _unreachable(address: str, timeout_s: float = 5.0) -> str:
    """Why nothing answers at a ``HOST:PORT`` or ``ray://HOST:PORT`` address ("" if a TCP
    connection opens, or the address is not of that form, such as ``auto``): Ray itself retries an
    address nobody listens on for minutes before it gives up."""
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        return ""
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            return ""
    except OSError as exc:
        return f"nothing answers at {hostport} ({exc.strerror or type(exc).__name__})"


class RayBackend:
    """Each chain is a Ray task (one CPU). With no address a local Ray with ``workers`` CPUs
    starts and stops with the run; with an address the run joins that cluster and leaves it."""

    name = "ray"

    def __init__(self, workers: int, address: str | None = None) -> None:
        try:
            import ray
        except ImportError as exc:
            raise ExperimentError("--backend ray needs Ray: pip install 'pacavatar[ray]'") from exc
        self.ray = ray
        self._started = False
        self._temp_dir = ""
        self._remote: dict[Any, Any] = {}
        if address and not ray.is_initialized() and (why := _unreachable(address)):
            raise ExperimentError(f"cannot start or reach Ray at {address}: {why}")
        if not ray.is_initialized():
            kw: dict[str, Any] = {"logging_level": logging.WARNING, "log_to_driver": False}
            try:
                if address:
                    ray.init(address=address, **kw)
                else:
                    # a private root for this run's Ray: another local Ray on the machine (a second run,
                    # another user) neither gets joined nor shares our session files; its processes
                    # reach each other on the loopback address, not on the machine's network address
                    self._temp_dir = tempfile.mkdtemp(prefix="ray-", dir="/tmp")
                    ray.init(
                        num_cpus=max(1, int(workers)),
                        include_dashboard=False,
                        _temp_dir=self._temp_dir,
                        _node_ip_address="127.0.0.1",
                        _system_config=LOCAL_RAY_SYSTEM_CONFIG,
                        **kw,
                    )
            except KeyboardInterrupt:
                self._started = True  # Ctrl-C while Ray was starting: stop what had started
                self.close()
                raise
            except Exception as exc:  # Ray raises ConnectionError, ValueError, RuntimeError ...
                self._started = True
                self.close()
                raise ExperimentError(
                    f"cannot start or reach Ray{f' at {address}' if address else ''}: {one_line(exc)}"
                ) from exc
            self._started = True
        self.workers = max(1, int(ray.cluster_resources().get("CPU", workers)))
        self.warm_pids: list[int] = []
        self.worker_niceness: list[int] = []  # the distinct niceness values the warm-up tasks ran at

    def start(self) -> None:
        """One warm-up task per CPU, all at once, so that each lands on its own worker and
        preloads there; returns when all are done. A worker that cannot import the project
        (a cluster node without it) fails here, before any chain, with one line."""
        warm = self.ray.remote(num_cpus=1, max_retries=0)(_warm_worker)
        try:
            warmed = self.ray.get([warm.remote() for _ in range(self.workers)])
            self.warm_pids = [pid for pid, _ in warmed]
            self.worker_niceness = sorted({nice for _, nice in warmed})
        except KeyboardInterrupt:
            self.close()
            raise
        except Exception as exc:  # a worker's error of any kind (Ray wraps it): say it once, stop Ray
            self.close()
            raise ExperimentError(f"the Ray workers cannot load the project: {one_line(exc)}") from exc

    def submit(self, fn: ChainFn, chain: Chain) -> Any:
        remote = self._remote.get(fn)
        if remote is None:
            # our own retry (run_chains) replaces Ray's, so that both backends retry the same way
            remote = self._remote[fn] = self.ray.remote(num_cpus=1, max_retries=0)(fn)
        return remote.remote(chain)

    def wait(self, handles: list[Any], timeout_s: float) -> list[Any]:
        ready, _ = self.ray.wait(handles, num_returns=1, timeout=timeout_s)
        return list(ready)

    def result(self, handle: Any) -> list[dict[str, Any]]:
        return self.ray.get(handle)

    def cancel(self, handles: Iterable[Any]) -> None:
        for h in handles:
            try:
                self.ray.cancel(h, force=True)
            except Exception as exc:  # noqa: BLE001 - already finished or gone (any error): nothing left to stop
                log.debug("ray.cancel: %s", exc)
        self.close()

    def close(self) -> None:
        if self._started:
            self.ray.shutdown()
            self._started = False
        if self._temp_dir:
            shutil.rmtree(self._temp_dir, ignore_errors=True)
            self._temp_dir = ""


def make_backend(name: str, workers: int, address: str | None = None) -> ProcessBackend | RayBackend:
    if name == "process":
        if address:
            raise ExperimentError("--ray-address needs --backend ray")
        return ProcessBackend(workers)
    if name == "ray":
        return RayBackend(workers, address)
    raise ExperimentError(f"unknown backend {name!r} (choose process or ray)")


def run_chains(
    backend: Any,
    fn: ChainFn,
    initial: list[Chain],
    follow_up: Callable[[Chain], tuple[list[Chain], list[ChainFailure]]] | None = None,
    retries: int = 1,
    on_success: Callable[[Chain, list[dict[str, Any]]], None] | None = None,
    poll_s: float = 0.5,
    max_in_flight: int | None = None,
    deadline: float | None = None,
    timing: dict[str, float] | None = None,
) -> tuple[dict[Chain, list[dict[str, Any]]], list[ChainFailure]]:
    """Run every chain (and those ``follow_up`` releases when a chain is resolved) to success or
    to ``1 + retries`` failed attempts. Returns the rows of each chain that succeeded and the
    failures; never drops a chain. ``follow_up(chain)`` is called once per resolved chain.

    At most ``max_in_flight`` chains are submitted at a time (default: all), in the order given;
    retries and released chains go to the front. After ``deadline`` (``time.monotonic()``) no chain
    is started: the running ones finish, the others are reported as not run.

    ``timing`` (if given) gets ``first_submit`` and ``last_resolved`` (``time.monotonic()``): the
    chains' part of the run, without the backend's start-up and shut-down."""
    results: dict[Chain, list[dict[str, Any]]] = {}
    failures: list[ChainFailure] = []
    pending: dict[Any, tuple[Chain, int]] = {}
    queue: deque[tuple[Chain, int]] = deque((c, 1) for c in initial)
    limit = max_in_flight if max_in_flight is not None and max_in_flight > 0 else None
    try:
        while queue or pending:
            if deadline is not None and time.monotonic() >= deadline and queue:
                failures.extend(ChainFailure(c, a - 1, "not run: the time budget ran out") for c, a in queue)
                queue.clear()
            while queue and (limit is None or len(pending) < limit):
                c, a = queue.popleft()
                if timing is not None:
                    timing.setdefault("first_submit", time.monotonic())
                pending[backend.submit(fn, c)] = (c, a)
            if not pending:
                continue
            for h in backend.wait(list(pending), poll_s):
                chain, attempt = pending.pop(h)
                if timing is not None:
                    timing["last_resolved"] = time.monotonic()
                try:
                    rows = backend.result(h)
                except Exception as exc:  # noqa: BLE001 - a chain's failure of any kind is retried, then reported
                    why = one_line(exc)
                    if attempt <= retries:
                        print(f"pacavatar experiment: {chain.label} failed ({why}); retrying", file=sys.stderr)
                        queue.appendleft((chain, attempt + 1))
                        continue
                    failures.append(ChainFailure(chain, attempt, why))
                else:
                    results[chain] = rows
                    if on_success is not None:
                        on_success(chain, rows)
                if follow_up is not None:
                    more, failed = follow_up(chain)
                    queue.extendleft((c, 1) for c in reversed(more))
                    failures.extend(failed)
    except BaseException:
        backend.cancel(list(pending))
        raise
    backend.close()
    return results, failures
