"""The background compilation of a session's numba kernels (pacavatar/jit.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numba
import pytest

from pacavatar import jit

SRC = str(Path(jit.__file__).resolve().parents[1])


def test_the_kernel_list_matches_the_code():
    """Every listed kernel is a numba dispatcher of the current code with loadable signatures, in
    order of first use (world first, the cognitive platform later): re-record the list with
    ``python -m pacavatar.jit --record`` when this fails."""
    entries = jit.load_kernel_list()
    assert len(entries) >= 15
    names = []
    for e in entries:
        disp = jit._dispatcher(e)
        assert disp is not None, e["qualname"]
        sigs = jit._signatures(e)
        assert sigs and len(sigs) == len(e["sigs"]), e["qualname"]
        names.append(f"{e['module']}.{e['qualname']}")
    assert names.index("pacavatar.world.camera._render") < names.index("pacavatar.learn._gng_kernels.fit_batch")


def test_missing_or_broken_list_gives_no_kernels(tmp_path):
    assert jit.load_kernel_list(tmp_path / "absent.json") == []
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert jit.load_kernel_list(bad) == []


def test_the_helper_is_off_when_asked(monkeypatch):
    monkeypatch.setattr(jit, "_started", False)
    monkeypatch.setenv("PACAVATAR_JIT_WARM", "0")
    assert jit.warm_in_background() is None


class _FakeHelper:
    def poll(self):
        return 0

    def wait(self, timeout=None):
        return 0


def test_the_helper_starts_once_per_process(monkeypatch):
    from numba.core import dispatcher

    calls = []
    monkeypatch.setattr(jit, "_started", False)
    monkeypatch.delenv("PACAVATAR_JIT_WARM", raising=False)
    monkeypatch.setattr(jit, "cold_kernels", lambda entries=None: [{"module": "m", "qualname": "q"}])
    helper = _FakeHelper()
    monkeypatch.setattr(jit.subprocess, "Popen", lambda *a, **k: calls.append((a, k)) or helper)
    monkeypatch.setattr(jit, "_helpers", [])
    monkeypatch.setattr(jit, "_queue", None)
    original = dispatcher.Dispatcher.compile
    assert jit.warm_in_background() is helper
    assert jit.warm_in_background() is None
    assert len(calls) == 1
    argv, kw = calls[0]
    assert argv[0][1:] == ["-m", "pacavatar.jit", "--helper"]
    assert kw["env"]["PACAVATAR_JIT_WARM"] == "0" and kw["stdout"] is subprocess.DEVNULL
    folder = Path(kw["env"]["PACAVATAR_JIT_CLAIMS"])
    # the helper has ended (poll() == 0): the compile wrapper goes and the claims folder with it
    for _ in range(200):
        if dispatcher.Dispatcher.compile is original and not folder.exists():
            break
        time.sleep(0.01)
    assert dispatcher.Dispatcher.compile is original
    assert not folder.exists()


def test_a_kernel_is_taken_by_one_process_only(tmp_path):
    claims = jit._Claims(tmp_path)
    assert claims.take("a.k") and not claims.take("a.k")
    assert not claims.is_done("a.k")
    claims.finish("a.k")
    assert claims.is_done("a.k")
    gone = jit._Claims(tmp_path / "gone")  # no folder (the session ended): nobody coordinates
    assert gone.take("a.k") and gone.is_done("a.k")


def test_two_cores_start_a_spare_helper(monkeypatch):
    calls = []
    monkeypatch.setattr(jit, "_started", False)
    monkeypatch.delenv("PACAVATAR_JIT_WARM", raising=False)
    two = [{"module": "m", "qualname": "q"}, {"module": "m", "qualname": "r"}]
    monkeypatch.setattr(jit, "cold_kernels", lambda entries=None: two)
    monkeypatch.setattr(jit.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(jit.subprocess, "Popen", lambda *a, **k: calls.append((a, k)) or _FakeHelper())
    monkeypatch.setattr(jit, "_helpers", [])
    monkeypatch.setattr(jit, "_queue", None)
    monkeypatch.setattr(jit, "_forked_spares", 0)
    assert jit.warm_in_background() is not None
    # one process, which forks the spare after its first kernel (where the OS can fork)
    assert [c[0][0][4:] for c in calls] == [["--fork-spare"]]
    assert jit.queue_stats()["helpers"] == 2


def test_without_fork_the_spare_is_a_process_of_its_own(monkeypatch):
    calls = []
    monkeypatch.setattr(jit, "_started", False)
    monkeypatch.delenv("PACAVATAR_JIT_WARM", raising=False)
    two = [{"module": "m", "qualname": "q"}, {"module": "m", "qualname": "r"}]
    monkeypatch.setattr(jit, "cold_kernels", lambda entries=None: two)
    monkeypatch.setattr(jit.os, "cpu_count", lambda: 2)
    monkeypatch.delattr(jit.os, "fork")
    monkeypatch.setattr(jit.subprocess, "Popen", lambda *a, **k: calls.append((a, k)) or _FakeHelper())
    monkeypatch.setattr(jit, "_helpers", [])
    monkeypatch.setattr(jit, "_queue", None)
    monkeypatch.setattr(jit, "_forked_spares", 0)
    assert jit.warm_in_background() is not None
    assert [c[0][0][4:] for c in calls] == [[], ["--spare"]]
    assert calls[0][1]["env"]["PACAVATAR_JIT_CLAIMS"] == calls[1][1]["env"]["PACAVATAR_JIT_CLAIMS"]
    assert jit.queue_stats()["helpers"] == 2


def test_helpers_started_early_are_shared_by_the_session(monkeypatch, tmp_path):
    """``start_early`` (before the imports, when the cache looks cold) starts the helpers once;
    the session's ``warm_in_background`` then waits on their queue, starting no others."""
    from numba.core import dispatcher

    calls = []
    monkeypatch.setattr(jit, "_started", False)
    monkeypatch.setattr(jit, "_early", None)
    monkeypatch.delenv("PACAVATAR_JIT_WARM", raising=False)
    monkeypatch.setattr(jit.os, "cpu_count", lambda: 2)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "empty-cache"))
    two = [e for e in jit.load_kernel_list() if e["qualname"] in ("_hash01", "project_on_closed_polyline")]
    monkeypatch.setattr(jit, "load_kernel_list", lambda path=None: two)
    monkeypatch.setattr(jit, "cold_kernels", lambda entries=None: two)
    monkeypatch.setattr(jit.subprocess, "Popen", lambda *a, **k: calls.append((a, k)) or _FakeHelper())
    monkeypatch.setattr(jit, "_helpers", [])
    monkeypatch.setattr(jit, "_queue", None)
    original = dispatcher.Dispatcher.compile
    try:
        assert jit.start_early() and not jit.start_early()
        assert [c[0][0][4:] for c in calls] == [["--fork-spare"]]
        assert jit.warm_in_background() is not None and len(calls) == 1
        assert jit._queue is not None and str(jit._queue.claims.folder) == calls[0][1]["env"]["PACAVATAR_JIT_CLAIMS"]
    finally:
        if jit._queue is not None:
            jit._queue.uninstall()
        dispatcher.Dispatcher.compile = original


def test_a_warm_looking_cache_starts_nothing_early(monkeypatch, tmp_path):
    monkeypatch.setattr(jit, "_started", False)
    monkeypatch.setattr(jit, "_early", None)
    monkeypatch.delenv("PACAVATAR_JIT_WARM", raising=False)
    monkeypatch.setattr(jit, "_looks_cold", lambda entries: False)
    monkeypatch.setattr(jit.subprocess, "Popen", lambda *a, **k: pytest.fail("a helper started"))
    assert not jit.start_early()


def _entries(*names):
    return [{"module": "m", "qualname": n} for n in names]


def test_a_helper_takes_the_kernel_the_session_waits_for_first(tmp_path):
    claims = jit._Claims(tmp_path)
    entries = _entries("a", "b", "c")
    claims.want("m.c")
    assert claims.wanted() == "m.c"
    mine: set[str] = set()
    got = []
    while (e := jit._next_kernel(entries, claims, False, mine)) is not None:
        mine.add(jit._key(e))
        got.append(e["qualname"])
    assert got == ["c", "a", "b"]
    claims.want(None)
    assert claims.wanted() is None


def test_a_spare_helper_compiles_only_while_the_session_waits(tmp_path):
    import threading

    claims = jit._Claims(tmp_path)
    entries = _entries("a", "b")
    assert claims.take("m.a")  # the first helper holds a; the session runs (wants nothing)
    threading.Timer(0.3, claims.want, args=("m.a",)).start()  # then waits for a
    t0 = time.monotonic()
    e = jit._next_kernel(entries, claims, True, set())
    assert e is not None and e["qualname"] == "b"  # the next free one, once the session waits
    assert time.monotonic() - t0 >= 0.25
    claims.want(None)
    assert jit._next_kernel(entries, claims, True, {"m.b"}) is None  # all taken: it ends
    gone = jit._Claims(tmp_path / "gone")  # the session has ended: the spare ends, the first helper goes on
    assert jit._next_kernel(entries, gone, True, set()) is None
    assert jit._next_kernel(entries, gone, False, {"m.a"})["qualname"] == "b"
    assert jit._next_kernel(entries, gone, False, {"m.a", "m.b"}) is None


_QUEUE_PROBE = """
import json, subprocess, sys, time, threading
from pathlib import Path
from pacavatar import jit
entries = jit.load_kernel_list(Path(sys.argv[1]))
claims = jit._Claims(sys.argv[2])
held = jit._key(entries[0])
assert claims.take(held)  # the helper holds the first kernel and never finishes it, then ends
disp = jit._dispatcher(entries[0])  # imported before the (fake) helper starts: its seconds are all waiting
helper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(float(__import__('sys').argv[1]))",
                           sys.argv[3]])
side = jit._SessionSide(entries, claims, [helper])
wanted = []
threading.Timer(0.5, lambda: wanted.append(claims.wanted())).start()
disp.compile(jit._signatures(entries[0])[0])
print(json.dumps({"waited_s": side.waited_s, "wanted": wanted, "compiled_here": side.compiled,
                  "second_claimed": claims.taken(jit._key(entries[1])), "left_wanted": claims.wanted(),
                  "compiled": len(disp.overloads)}))
side.uninstall()
"""


@pytest.mark.slow
def test_the_session_waits_for_the_kernel_a_helper_holds_and_compiles_nothing_else(tmp_path):
    """The session needs a kernel a helper holds: it names it (``want``), compiles nothing else
    meanwhile, waits while the helper lives, and compiles the kernel itself once no helper is left."""
    names = ("_hash01", "project_on_closed_polyline")
    entries = [next(e for e in jit.load_kernel_list() if e["qualname"] == n) for n in names]
    (tmp_path / "two.json").write_text(json.dumps({"kernels": entries}))
    (tmp_path / "claims").mkdir()
    out = _run_args(_QUEUE_PROBE, tmp_path / "cache", [str(tmp_path / "two.json"), str(tmp_path / "claims"), "2"])
    r = json.loads(out.strip().splitlines()[-1])
    assert r["wanted"] == ["pacavatar.world.camera._hash01"] and r["left_wanted"] is None
    assert not r["second_claimed"]  # nothing compiled ahead in the session's process
    assert r["compiled_here"] == ["pacavatar.world.camera._hash01"] and r["compiled"] == 1
    assert r["waited_s"] > 1.0  # it waited for the (fake) helper holding the kernel until that ended


def _run(code: str, cache: Path) -> str:
    return _run_args(code, cache, [])


def _run_args(code: str, cache: Path, args: list[str]) -> str:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=SRC, PACAVATAR_JIT_WARM="0")
    return subprocess.run(
        [sys.executable, "-c", code, *args], env=env, capture_output=True, text=True, check=True, timeout=300
    ).stdout


def test_compiled_kernels_are_found_in_the_cache_by_another_process(tmp_path):
    """What the helper compiles, the session's process finds in the cache (and so does not
    compile again); before, the kernel is cold."""
    entry = next(e for e in jit.load_kernel_list() if e["qualname"] == "_hash01")
    (tmp_path / "one.json").write_text(json.dumps({"kernels": [entry]}))
    probe = (
        "from pathlib import Path; from pacavatar import jit; "
        f"e = jit.load_kernel_list(Path({str(tmp_path / 'one.json')!r})); "
        "print(jit._looks_cold(e), len(jit.cold_kernels(e)))"
    )
    # ``_looks_cold`` (start_early's guess without numba) finds numba's index file where numba puts it
    assert _run(probe, tmp_path / "cache").split() == ["True", "1"]
    compile_it = (
        "from pathlib import Path; from pacavatar import jit; "
        f"print(len(jit.compile_kernels(jit.load_kernel_list(Path({str(tmp_path / 'one.json')!r})))))"
    )
    assert _run(compile_it, tmp_path / "cache").split() == ["1"]
    assert _run(probe, tmp_path / "cache").split() == ["False", "0"]


@pytest.mark.parametrize(
    "bad",
    [
        {"module": "pacavatar.world.camera", "qualname": "no_such_kernel", "pickled": []},
        {"module": "pacavatar.no_such_module", "qualname": "k", "pickled": []},
    ],
)
def test_stale_entries_are_skipped(bad):
    assert jit.cold_kernels([bad]) == []
    assert jit.compile_kernels([bad]) == []


def test_a_helper_process_compiles_the_list_into_the_cache_wanted_kernel_first(tmp_path):
    """``python -m pacavatar.jit --helper`` on a cold cache: the kernel the session waits for
    first, then the rest of the list; every kernel done and in the cache when it ends."""
    names = ("_hash01", "project_on_closed_polyline")
    entries = [next(e for e in jit.load_kernel_list() if e["qualname"] == n) for n in names]
    (tmp_path / "two.json").write_text(json.dumps({"kernels": entries}))
    claims = jit._Claims(tmp_path / "claims")
    claims.folder.mkdir()
    claims.want(jit._key(entries[1]))
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=SRC, PACAVATAR_JIT_WARM="0")
    env["PACAVATAR_JIT_CLAIMS"] = str(claims.folder)
    out = subprocess.run(
        [sys.executable, "-m", "pacavatar.jit", "--helper", "--verbose", "--kernels", str(tmp_path / "two.json")],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    ).stdout
    assert [line.split()[-1] for line in out.splitlines()] == [jit._key(entries[1]), jit._key(entries[0])]
    assert all(claims.is_done(jit._key(e)) for e in entries)
    probe = (
        "from pathlib import Path; from pacavatar import jit; "
        f"print(len(jit.cold_kernels(jit.load_kernel_list(Path({str(tmp_path / 'two.json')!r})))))"
    )
    assert _run(probe, tmp_path / "cache").split() == ["0"]


@numba.njit
def _shared_callee(x):
    return x + 1


@numba.njit
def _calls_shared(x):
    return _shared_callee(x)


@numba.njit
def _calls_shared_too(x):
    return 2 * _shared_callee(x)


@numba.njit
def _calls_nothing(x):
    return x


def test_a_kernel_sharing_callees_with_the_previous_one_is_compiled_by_the_same_helper(tmp_path, monkeypatch):
    """The next kernel of the list that calls a kernel its predecessor calls too (as ``_predict_at``
    after ``_cycle`` did, sharing ``_encode``) is held by the helper taking the predecessor, so the
    shared callee compiles in one process; a neighbour sharing nothing (or already taken) is left
    to the queue."""
    kernels = {k.__name__: k for k in (_calls_shared, _calls_shared_too, _calls_nothing)}
    monkeypatch.setattr(jit, "_dispatcher", lambda e: kernels[e["qualname"]])
    entries = _entries("_calls_shared", "_calls_shared_too", "_calls_nothing")
    claims = jit._Claims(tmp_path)
    assert jit._callees(_calls_shared) == {_shared_callee}
    assert jit._sharing_follower(entries, entries[0], claims) is entries[1]
    assert claims.taken("m._calls_shared_too")
    assert jit._sharing_follower(entries, entries[0], claims) is None  # (taken now)
    assert jit._sharing_follower(entries, entries[1], claims) is None  # shares nothing with the next
    assert not claims.taken("m._calls_nothing")
    assert jit._sharing_follower(entries, entries[2], claims) is None  # the last one
