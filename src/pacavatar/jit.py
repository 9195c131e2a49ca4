"""Numba compilation of a session's kernels, in parallel with the session on a cold cache.

Every kernel is ``@njit(cache=True)``: compiled on first use, then loaded from the cache beside the
sources (``__pycache__``) by later runs. A fresh clone has no cache, and a default session uses 28
top-level kernels (~24 s of CPU in the helpers below, ``PACAVATAR_JIT_LOG``; the largest: the
platform's ``_cycle`` 3.5 s, the GNG's ``fit_batch`` 3.0 s, SLAM's ``branch_and_bound`` 2.8 s, the
camera's ``_render`` 1.8 s, the robot's ``advance`` 1.7 s, ``gauss_newton_refine`` 1.3 s, the gaze
filter's ``classify`` 1.2 s), first needed in this order: the world, the devices and SLAM within
the first second of session CPU, the cognitive platform at ~4.5 s, loop closure at ~15 s, the
report's last. Every kernel up to ``_cycle`` is on the first run's critical path (the session waits
for what is not compiled when it gets there); loop closure's usually is done by then. The cost is
numba's own (typing and lowering, ~2/3; LLVM ~1/3, so ``NUMBA_OPT=2`` saves ~2 %), ~0.1 s per
compiled function and roughly proportional to the code: what a run never executes but a kernel
contains is compiled all the same (``fit_batch``'s ``gng_u`` prunes the GNG-U removal instead).
A helper function compiles once per distinct argument types: pass it int64, not a literal constant,
a ``-1`` start value or an int32 element, or it compiles again (``learn/_gng_kernels.py``).

``warm_in_background()`` (called once per process when a session is built) starts helper
processes, ``python -m pacavatar.jit --helper``, when some of the kernels a default session uses are
not in the cache, and they share the list (``jit_kernels.json``, recorded from a default demo by
``python -m pacavatar.jit --record``, in order of first use) as a queue: a helper takes the next
kernel nobody has taken by creating its claim file in a folder all know (``PACAVATAR_JIT_CLAIMS``),
and writes its ``.done`` file when the kernel is in the cache. The session's process compiles none
of them itself while a helper lives (a wrapper around numba's ``Dispatcher.compile``, installed only
then): when it first calls a kernel that is not done, it names it in the folder's ``want`` file (the
next free helper takes that one first), waits, and loads it from the cache (numba reads a kernel's
cache index at its first call). With two cores a second, spare helper (``--spare``) compiles only
while the session waits, so both cores compile at the start and the session has a core of its own
once it runs; the first helper forks it after its own first kernel (``--fork-spare``, where the OS
can fork), so numba's import and set-up (~1.3 s of CPU) are paid once, not twice on the cores the
session imports on; the session's process never holds LLVM's memory of a compilation (its peak stays that
of a warm run) and no kernel is compiled twice.

``start_early()`` (``pacavatar demo``, before its imports) starts the same helpers 1-2 s sooner
when the cache looks cold (no index file of a listed kernel; no numba import); the session's
``warm_in_background`` then joins their queue. ``PACAVATAR_JIT_LOG=FILE``: each helper appends
``pid start cpu_s kernel`` per kernel, and ``queue_stats()["waits"]`` has the session's first use of
each kernel and its wait (to measure a cold run).

Nothing depends on the helpers: if they die or are stopped, the session compiles what is left as
before; a stale entry in the list (a kernel renamed or a signature changed) is skipped; results
are the same bit for bit (the same code is compiled either way). ``PACAVATAR_JIT_WARM=0`` turns
the helper off.
"""

from __future__ import annotations

import atexit
import base64
import gc
import hashlib
import importlib
import json
import logging
import os
import pickle
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

__all__ = [
    "KERNELS_FILE",
    "cold_kernels",
    "compile_kernels",
    "load_kernel_list",
    "queue_stats",
    "start_early",
    "stop_helper",
    "warm_in_background",
]

log = logging.getLogger(__name__)

KERNELS_FILE = Path(__file__).with_name("jit_kernels.json")
_ENV = "PACAVATAR_JIT_WARM"
_CLAIMS_ENV = "PACAVATAR_JIT_CLAIMS"
_LOG_ENV = "PACAVATAR_JIT_LOG"  # a file each helper appends ``pid start_s cpu_s key`` to per kernel (benchmarks)
_WAIT_S = 300.0  # the longest the session waits for one kernel the helper holds
_started = False
_helpers: list[subprocess.Popen] = []
_queue: _SessionSide | None = None  # the session's side of the shared queue while a helper runs
_early: str | None = None  # the claims folder of helpers ``start_early`` started
_forked_spares = 0  # spare helpers the helpers this process started fork themselves


def load_kernel_list(path: Path = KERNELS_FILE) -> list[dict[str, Any]]:
    """Entries ``{"module", "qualname", "sigs": [repr...], "pickled": [b64...]}`` in order of first
    use; ``[]`` when the file is missing or unreadable."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return []
    return [e for e in data.get("kernels", []) if isinstance(e, dict) and "module" in e and "qualname" in e]


def _dispatcher(entry: dict[str, Any]) -> Any:
    obj: Any = importlib.import_module(entry["module"])
    for part in entry["qualname"].split("."):
        obj = getattr(obj, part)
    return obj if hasattr(obj, "_cache") and hasattr(obj, "compile") else None


def _signatures(entry: dict[str, Any]) -> list[tuple]:
    out = []
    for s in entry.get("pickled", []):
        try:
            out.append(pickle.loads(base64.b64decode(s)))
        except Exception:  # noqa: BLE001 - a list recorded under another numba version: skip that signature
            continue
    return out


def _is_cached(disp: Any, sig: tuple) -> bool:
    # numba has no public query of its on-disk cache: its dispatcher's cache index is read directly
    cache = disp._cache  # noqa: SLF001
    impl = getattr(cache, "_cache_file", None)
    if impl is None:  # caching disabled for this dispatcher
        return True
    from numba.core.registry import cpu_target

    key = cache._index_key(sig, cpu_target.target_context.codegen())  # noqa: SLF001
    return key in impl._load_index()  # noqa: SLF001


def _key(entry: dict[str, Any]) -> str:
    return f"{entry['module']}.{entry['qualname']}"


class _Claims:
    """The shared queue: one folder, ``KEY.claim`` (created exclusively: the taker) and
    ``KEY.done`` (the kernel is in the cache, or its compilation failed) per kernel, and ``want``
    (the kernel the session is waiting for, taken first by the next free helper)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)

    def take(self, key: str) -> bool:
        """True if this process now holds ``key`` (or the folder is gone: nobody coordinates)."""
        try:
            os.close(os.open(self.folder / f"{key}.claim", os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            return False
        except OSError:
            return True
        return True

    def taken(self, key: str) -> bool:
        return (self.folder / f"{key}.claim").exists()

    def finish(self, key: str) -> None:
        try:
            (self.folder / f"{key}.done").touch()
        except OSError:
            pass

    def is_done(self, key: str) -> bool:
        return (self.folder / f"{key}.done").exists() or not self.folder.is_dir()

    def want(self, key: str | None) -> None:
        """The session waits for ``key`` (``None``: it waits no more)."""
        try:
            if key is None:
                (self.folder / "want").unlink(missing_ok=True)
            else:
                tmp = self.folder / f"want.{os.getpid()}"
                tmp.write_text(key)
                os.replace(tmp, self.folder / "want")
        except OSError:
            pass

    def wanted(self) -> str | None:
        try:
            return (self.folder / "want").read_text() or None
        except OSError:
            return None


def _compile_entry(disp: Any, entry: dict[str, Any], skip_cached: bool, compile_fn: Any = None) -> None:
    for sig in _signatures(entry):
        if skip_cached and _is_cached(disp, sig):
            continue  # written meanwhile by the session (or another helper)
        (compile_fn or disp.compile)(sig)


def _next_kernel(entries: list[dict[str, Any]], claims: _Claims, spare: bool, mine: set[str]) -> dict[str, Any] | None:
    """What a helper compiles next (and now holds; ``mine``: what it already took): the kernel the
    session waits for if nobody has it, else the first free one of the list; a spare helper takes
    one only while the session waits. ``None``: the list is all taken, the helper ends."""
    by_key = {_key(e): e for e in entries if _key(e) not in mine}
    polls = 0
    while True:
        want = claims.wanted()
        if want in by_key and claims.take(want):
            return by_key[want]
        if not claims.folder.is_dir():
            if spare:
                return None  # the session has ended: the first helper compiles the rest of the list
        elif spare and want is None:
            if polls % 50 == 0 and all(claims.taken(k) for k in by_key):
                return None
            polls += 1
            time.sleep(0.01)  # the session runs: a spare helper leaves it the second core
            continue
        for k, e in by_key.items():
            if claims.take(k):
                return e
        return None


def _helper_main(
    entries: list[dict[str, Any]], claims: _Claims, verbose: bool, spare: bool = False, fork_spare: bool = False
) -> None:
    """The helper's loop (``_next_kernel``), until every kernel of the list is taken. With
    ``fork_spare`` it forks the spare helper after its first kernel (``_fork_spare``) and ends only
    when that one has."""
    mine: set[str] = set()
    log_path = os.environ.get(_LOG_ENV)
    follow: dict[str, Any] | None = None
    child = 0
    while (e := follow or _next_kernel(entries, claims, spare, mine)) is not None:
        key = _key(e)
        mine.add(key)
        follow = _sharing_follower(entries, e, claims)
        t0 = time.process_time()
        w0 = time.time()
        try:
            disp = _dispatcher(e)
            if disp is not None:
                _compile_entry(disp, e, skip_cached=True)
        except Exception as exc:  # noqa: BLE001 - a stale entry: the session compiles what it really needs
            log.debug("jit helper: %s skipped: %s", key, exc)
        finally:
            claims.finish(key)
        if verbose:
            print(f"{time.process_time() - t0:7.2f} s  {key}", flush=True)
        if log_path:
            with open(log_path, "a") as f:
                f.write(f"{os.getpid()} {w0:.3f} {time.process_time() - t0:.3f} {key}\n")
        if fork_spare and not child:
            fork_spare = False
            child = _fork_spare(entries, claims, verbose)
    if child:
        # (the session waits while this process lives: it must not compile what the spare still holds)
        os.waitpid(child, 0)


def _fork_spare(entries: list[dict[str, Any]], claims: _Claims, verbose: bool) -> int:
    """Fork the spare helper from the first one once that has compiled a kernel (its pid; 0 when
    it cannot fork). A spare started as a process of its own paid ~1.3 s of CPU for numba's import
    and its first compilation (numba's own set-up) while the session imported on the same two
    cores; forked, it shares those with the first helper, and the callees the first has compiled.
    The first helper is the only process on the session's second core meanwhile."""
    if not hasattr(os, "fork"):
        return 0
    sys.stdout.flush()
    try:
        pid = os.fork()
    except OSError as exc:
        log.debug("jit helper: cannot fork a spare: %s", exc)
        return 0
    if pid == 0:  # the spare: its own loop, then out without the parent's exit handlers
        code = 0
        try:
            _helper_main(entries, claims, verbose, spare=True)
        except BaseException:  # noqa: BLE001 - the first helper goes on with the list
            code = 1
        finally:
            sys.stdout.flush()
            os._exit(code)
    return pid


def _callees(disp: Any) -> set[Any]:
    """The numba dispatchers a kernel calls, directly or further down (by the global names its
    code uses): what compiling it compiles too, in this process."""
    out: set[Any] = set()
    todo = [disp]
    while todo:
        f = todo.pop().py_func
        for name in f.__code__.co_names:
            g = f.__globals__.get(name)
            if g is not None and hasattr(g, "py_func") and hasattr(g, "compile") and g not in out:
                out.add(g)
                todo.append(g)
    return out


def _sharing_follower(entries: list[dict[str, Any]], e: dict[str, Any], claims: _Claims) -> dict[str, Any] | None:
    """The next kernel of the list after ``e``, now held by this helper, if it calls a kernel ``e``
    calls too (the platform's ``_predict_at`` after ``_cycle``: both call ``_encode``, ~0.5 s of
    CPU to compile, and ``_readout``, compiled twice anyway: ``_predict_at`` gets a read-only ``W``):
    compiled right after ``e`` in the same process, a callee of the same argument types is compiled
    once, not again in the other helper. The session uses it right after ``e`` anyway."""
    keys = [_key(x) for x in entries]
    i = keys.index(_key(e)) + 1
    if i >= len(entries) or claims.taken(keys[i]):
        return None
    try:
        a, b = _dispatcher(e), _dispatcher(entries[i])
        shared = a is not None and b is not None and bool(_callees(a) & _callees(b))
    except Exception:  # noqa: BLE001 - a stale entry: no pairing
        return None
    return entries[i] if shared and claims.take(keys[i]) else None


class _SessionSide:
    """The session's side of the queue: wraps ``Dispatcher.compile`` (numba has no hook before a
    compilation) for the top-level kernels of the list while a helper runs. The session compiles
    none of them itself while one lives: it asks for the one it needs (``_Claims.want``) and waits
    until it is in the cache, then loads it."""

    def __init__(self, entries: list[dict[str, Any]], claims: _Claims, helpers: list[subprocess.Popen]) -> None:
        from numba.core import dispatcher

        self.entries = entries
        self.claims = claims
        self.helpers = helpers
        self.index = {_key(e): i for i, e in enumerate(entries)}
        self.lock = threading.RLock()
        self.depth = 0  # > 0 inside a compilation (a callee's: passed through)
        self.waited_s = 0.0  # wall seconds the session waited for kernels the helpers compiled
        self.compiled: list[str] = []  # the listed kernels this process compiled (no helper left)
        self.compile_s = 0.0  # wall seconds this process spent compiling listed kernels
        self.started = time.time()  # (the helpers' start)
        self.waits: list[tuple[str, float, float]] = []  # (kernel, first use after `started`, wall s waited)
        self._cls = dispatcher.Dispatcher
        self._orig = dispatcher.Dispatcher.compile
        side = self

        def compile_hook(disp: Any, sig: Any) -> Any:
            return side.compile(disp, sig)

        self._cls.compile = compile_hook  # type: ignore[method-assign,assignment]

    def uninstall(self) -> None:
        if self._cls.compile is not self._orig:
            self._cls.compile = self._orig  # type: ignore[method-assign]

    def _helper_alive(self) -> bool:
        return any(h.poll() is None for h in self.helpers)

    def compile(self, disp: Any, sig: Any) -> Any:
        key = f"{disp.py_func.__module__}.{disp.py_func.__qualname__}"
        with self.lock:
            if key not in self.index or self.depth:  # not a listed kernel, or a callee compiled inside another
                return self._compile(disp, sig)
            self.waits.append((key, time.time() - self.started, 0.0))  # first use (waited 0: it was done)
            if not self.claims.is_done(key):
                t0 = time.monotonic()
                self.claims.want(key)
                try:
                    while not self.claims.is_done(key) and self._helper_alive() and time.monotonic() - t0 < _WAIT_S:
                        time.sleep(0.005)
                finally:
                    self.claims.want(None)
                self.waited_s += time.monotonic() - t0
                self.waits[-1] = (key, self.waits[-1][1], time.monotonic() - t0)
                if not self.claims.is_done(key):  # no helper left to compile it (or one ended holding it)
                    self.claims.take(key)
                    t0 = time.monotonic()
                    try:
                        return self._compile(disp, sig)
                    finally:
                        self.claims.finish(key)
                        self.compiled.append(key)
                        self.compile_s += time.monotonic() - t0
            return self._compile(disp, sig)  # from the cache the helper wrote

    def _compile(self, disp: Any, sig: Any) -> Any:
        self.depth += 1
        try:
            return self._orig(disp, sig)
        finally:
            self.depth -= 1


def cold_kernels(entries: list[dict[str, Any]] | None = None) -> list[dict[str, Any]]:
    """The entries with at least one signature not in the cache (stale entries are dropped)."""
    out = []
    for e in load_kernel_list() if entries is None else entries:
        try:
            disp = _dispatcher(e)
        except (ImportError, AttributeError):
            continue
        if disp is None:
            continue
        if any(not _is_cached(disp, sig) for sig in _signatures(e)):
            out.append(e)
    return out


def compile_kernels(entries: list[dict[str, Any]], skip_cached: bool = True) -> list[tuple[str, float]]:
    """Compile every signature of ``entries`` in order (``skip_cached``: those not in the cache by
    then; else they are loaded from it); returns the CPU seconds per kernel. A signature that no
    longer compiles is skipped with a debug line."""
    times = []
    for e in entries:
        t0 = time.process_time()
        try:
            disp = _dispatcher(e)
            if disp is None:
                continue
            _compile_entry(disp, e, skip_cached)
        except Exception as exc:  # noqa: BLE001 - a stale entry: the session compiles what it really needs
            log.debug("jit warm: %s.%s skipped: %s", e["module"], e["qualname"], exc)
            continue
        times.append((f"{e['module']}.{e['qualname']}", time.process_time() - t0))
    return times


def warm_in_background() -> subprocess.Popen | None:
    """Start the helper processes (once per process) if kernels of the list are not cached, and
    share the list with them (``_SessionSide``); returns the first helper."""
    global _started, _helpers, _queue
    if _started or os.environ.get(_ENV, "1") == "0" or os.environ.get("NUMBA_DISABLE_JIT", "0") == "1":
        return None
    _started = True
    entries = load_kernel_list()
    if not entries:
        return None
    cold = cold_kernels(entries)
    if not cold:
        return None  # (helpers ``start_early`` started find every kernel cached and end)
    # helpers ``start_early`` started: the same helpers and folder (the kernels they have done are not cold)
    folder = _early if _early is not None else _spawn_helpers(spare=len(cold) >= 2)
    if folder is None:
        return None
    try:
        side = _SessionSide(cold, _Claims(folder), list(_helpers))
    except Exception as exc:  # noqa: BLE001 - numba changed its dispatcher: the helpers still fill the cache
        log.debug("jit warm: no shared queue: %s", exc)
        return _helpers[0]
    _queue = side
    threading.Thread(target=_unhook_after_helper, args=(side, folder), name="jit-helper-wait", daemon=True).start()
    # a session that ends before its helpers leaves no claims behind: the first helper, finding no
    # folder, compiles the rest of the list on its own (``_Claims.take``); the spare one ends
    atexit.register(_remove, folder)
    return _helpers[0]


def _spawn_helpers(spare: bool) -> str | None:
    """Start the helpers on a new claims folder (returned; None if none started): the first works
    through the list, a spare one (with a second core) compiles only while the session waits."""
    global _forked_spares
    folder = tempfile.mkdtemp(prefix="pacavatar-jit-")
    env = dict(os.environ, **{_ENV: "0", _CLAIMS_ENV: folder})
    two = (os.cpu_count() or 1) >= 2 and spare
    # the spare is forked by the first helper (``_fork_spare``) where the OS can fork, else its own process
    if two and hasattr(os, "fork"):
        roles: list[list[str]] = [["--fork-spare"]]
    else:
        roles = [[], ["--spare"]] if two else [[]]
    for extra in roles:
        try:
            _helpers.append(
                subprocess.Popen(
                    [sys.executable, "-m", "pacavatar.jit", "--helper", *extra],
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    env=env,
                    start_new_session=True,
                )
            )
            _forked_spares += "--fork-spare" in extra  # (counted once its helper runs)
        except OSError as exc:
            log.debug("jit warm: cannot start a helper: %s", exc)
    if not _helpers:
        _remove(folder)
        return None
    return folder


def _cache_index_glob(entry: dict[str, Any]) -> tuple[Path, str] | None:
    """Where numba keeps the cache index of a listed kernel and the pattern of its name (any source
    line), found without importing numba or the kernel's module: numba's own two usual places
    (``$NUMBA_CACHE_DIR/<folder>_<sha1 of the folder>``, else ``__pycache__`` beside the source);
    None when the kernel is not a file of this package."""
    parts = entry["module"].split(".")
    if parts[0] != __name__.split(".")[0]:
        return None
    src = Path(__file__).resolve().parent.joinpath(*parts[1:]).with_suffix(".py")
    if not src.is_file():
        return None
    root = os.environ.get("NUMBA_CACHE_DIR")
    if root:
        d = str(src.parent)
        folder = Path(root) / f"{src.parent.name}_{hashlib.sha1(d.encode()).hexdigest()}"
    else:
        folder = src.parent / "__pycache__"
    name = f"{src.stem}.{entry['qualname']}".replace("<", "").replace(">", "")
    tag = f"py{sys.version_info[0]}{sys.version_info[1]}{getattr(sys, 'abiflags', '')}"
    return folder, f"{name}-*.{tag}.nbi"


def _looks_cold(entries: list[dict[str, Any]]) -> bool:
    """A cheap guess (no numba): some listed kernel has no cache index at all. A kernel whose index
    is there but stale looks warm: the session's exact check (``cold_kernels``) then starts the
    helpers as before."""
    for e in entries:
        where = _cache_index_glob(e)
        if where is not None and not any(where[0].glob(where[1])):
            return True
    return False


def start_early() -> bool:
    """Start the helpers before the session's imports (``pacavatar demo``, benchmarks) when the
    cache looks cold (``_looks_cold``: no numba import, a few milliseconds); ``warm_in_background``
    then shares their queue. On a fresh clone the helpers get the ~1-2 s the session's imports take.
    True if they started."""
    global _early
    if _early is not None or _started or os.environ.get(_ENV, "1") == "0":
        return False
    if os.environ.get("NUMBA_DISABLE_JIT", "0") == "1":
        return False
    entries = load_kernel_list()
    if not entries or not _looks_cold(entries):
        return False
    _early = _spawn_helpers(spare=len(entries) >= 2)
    if _early is not None:
        atexit.register(_remove, _early)  # (a process that never builds a session)
    return _early is not None


def queue_stats() -> dict[str, Any] | None:
    """What the session's process did of the shared queue (None when no helper ran): the listed
    kernels it compiled itself, how many of them ahead while it waited, the wall seconds it spent
    compiling and waiting for the helper (benchmarks print it)."""
    if _queue is None:
        return None
    q = _queue
    return {
        "listed": len(q.entries),
        "helpers": len(q.helpers) + _forked_spares,
        "compiled_here": len(q.compiled),
        "compiled_ahead": 0,  # (the session no longer compiles ahead while it waits: a spare helper does)
        "compile_s": q.compile_s,
        "waited_s": q.waited_s,
        "started": q.started,
        "waits": list(q.waits),
    }


def _remove(folder: str | Path) -> None:
    import shutil

    shutil.rmtree(folder, ignore_errors=True)


def _unhook_after_helper(side: _SessionSide, folder: str) -> None:
    """When the helpers have ended, the wrapper goes and the claims folder with it."""
    for h in side.helpers:
        h.wait()
    with side.lock:
        side.uninstall()
    _remove(folder)


def stop_helper() -> None:
    """Stop this process's helpers that still run (benchmarks; a user's helper may finish)."""
    for h in _helpers:
        if h.poll() is None:
            _signal_group(h, signal.SIGTERM)  # (a forked spare is in the helper's process group)
            try:
                h.wait(timeout=5)
            except subprocess.TimeoutExpired:
                _signal_group(h, signal.SIGKILL)


def _signal_group(h: subprocess.Popen, sig: int) -> None:
    """``sig`` to the helper and the spare it forked (it leads its own process group)."""
    try:
        os.killpg(h.pid, sig)
    except (OSError, AttributeError):
        h.send_signal(sig)


def _first_use_recorder(orig: Any) -> tuple[Any, list[Any]]:
    """A wrapper of ``Dispatcher.compile`` (``orig``) and the list it appends the package's
    top-level kernels to, in order of first use. Whether a compilation is a callee's (inside
    another) is counted per thread: the session calls kernels from several threads (the camera's
    rows, the robot's loop), and a kernel first called on one thread while another compiles is a
    top-level one all the same (a shared counter dropped four such kernels from the list)."""
    order: list[Any] = []
    local = threading.local()

    def compile_hook(self: Any, sig: Any) -> Any:
        depth = getattr(local, "depth", 0)
        if depth == 0 and self.py_func.__module__.startswith("pacavatar.") and self not in order:
            order.append(self)
        local.depth = depth + 1
        try:
            return orig(self, sig)
        finally:
            local.depth = depth

    return compile_hook, order


def _record(duration_s: float | None) -> list[dict[str, Any]]:
    """Run a default demo (recording and report included; ``duration_s`` None: the default's) and
    list the top-level kernels it compiles or loads, in order of first use, with their signatures
    (the helpers compile in this order: a shorter demo than the default would order them otherwise)."""
    import tempfile

    from numba.core import dispatcher

    orig = dispatcher.Dispatcher.compile
    compile_hook, order = _first_use_recorder(orig)
    # numba has no hook for "a kernel is being compiled": its method is wrapped for this one run
    dispatcher.Dispatcher.compile = compile_hook  # type: ignore[method-assign]
    try:
        from pacavatar.config import SessionConfig, SystemConfig
        from pacavatar.nodes.session import Session
        from pacavatar.record.report import write_report

        with tempfile.TemporaryDirectory() as d:
            sc = SessionConfig() if duration_s is None else SessionConfig(duration_s=duration_s)
            r = Session(SystemConfig(session=sc), mcap_path=Path(d) / "s.mcap").run()
            write_report(Path(d) / "r.html", r)
    finally:
        dispatcher.Dispatcher.compile = orig  # type: ignore[method-assign]
    out = []
    for disp in order:
        sigs = list(disp.signatures)
        out.append(
            {
                "module": disp.py_func.__module__,
                "qualname": disp.py_func.__qualname__,
                "sigs": [repr(s) for s in sigs],
                "pickled": [base64.b64encode(pickle.dumps(s)).decode() for s in sigs],
            }
        )
    return out


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description="compile the session's numba kernels into the cache")
    ap.add_argument("--reverse", action="store_true", help="last-used kernels first")
    ap.add_argument("--helper", action="store_true", help=f"share the list through ${_CLAIMS_ENV}")
    ap.add_argument("--spare", action="store_true", help="with --helper: compile only while the session waits")
    ap.add_argument("--fork-spare", action="store_true", help="with --helper: fork a --spare after the first kernel")
    ap.add_argument("--record", action="store_true", help=f"rewrite {KERNELS_FILE.name} from a default demo")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds of the recorded demo (default's)")
    ap.add_argument("--kernels", default=None, metavar="FILE", help=f"not {KERNELS_FILE.name}")
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args(argv)
    if args.record:
        kernels = _record(args.duration)
        KERNELS_FILE.write_text(
            json.dumps({"numba_kernels_in_order_of_first_use": len(kernels), "kernels": kernels}, indent=1) + "\n"
        )
        print(f"{KERNELS_FILE}: {len(kernels)} kernels")
        return 0
    listed = load_kernel_list(Path(args.kernels)) if args.kernels else load_kernel_list()
    claims = os.environ.get(_CLAIMS_ENV)
    if args.helper and claims:
        # numba's compiler makes millions of short-lived objects: with CPython's default thresholds
        # (700, 10, 10) the cycle collector takes ~8 % of a helper's CPU (the default demo's list in
        # one process: 28.5 s of CPU, 26.3 s with these, peak 328 -> 366 MB; gc off: 25.6 s, 512 MB)
        gc.set_threshold(50_000, 20, 100)
        # each kernel's module is imported when its turn comes (a cached one is skipped then), not all
        # first: the session waits for the first kernel, and all of them take ~0.7 s more to import
        _helper_main(listed, _Claims(claims), args.verbose, spare=args.spare, fork_spare=args.fork_spare)
        return 0
    entries = cold_kernels(listed)
    if args.reverse:
        entries = entries[::-1]
    for name, dt in compile_kernels(entries):
        if args.verbose:
            print(f"{dt:7.2f} s  {name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
