"""The first compile helper forks the spare one (pacavatar/jit.py, ``--fork-spare``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from pacavatar import jit

SRC = str(Path(jit.__file__).resolve().parents[1])


@pytest.mark.skipif(not hasattr(os, "fork"), reason="the OS cannot fork: the spare is a process of its own")
def test_a_forked_spare_shares_the_list_and_the_helper_ends_after_it(tmp_path):
    """A helper started with ``--fork-spare`` forks the spare after its first kernel; while the
    session waits both take kernels from the list, no kernel is compiled twice, every kernel is in
    the cache when the helper process ends (it waits for its spare), and the spare's CPU counts
    in the helper's children."""
    names = ("_hash01", "project_on_closed_polyline", "points_in_polygon")
    entries = [next(e for e in jit.load_kernel_list() if e["qualname"] == n) for n in names]
    (tmp_path / "three.json").write_text(json.dumps({"kernels": entries}))
    claims = jit._Claims(tmp_path / "claims")
    claims.folder.mkdir()
    claims.want(jit._key(entries[0]))  # the session waits (the spare compiles only then)
    log = tmp_path / "jit.log"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=SRC, PACAVATAR_JIT_WARM="0")
    env["PACAVATAR_JIT_CLAIMS"] = str(claims.folder)
    env["PACAVATAR_JIT_LOG"] = str(log)
    subprocess.run(
        [sys.executable, "-m", "pacavatar.jit", "--helper", "--fork-spare", "--kernels", str(tmp_path / "three.json")],
        env=env,
        check=True,
        timeout=300,
    )
    rows = [line.split() for line in log.read_text().splitlines()]
    assert sorted(r[3] for r in rows) == sorted(jit._key(e) for e in entries)  # each kernel once
    assert rows[0][3] == jit._key(entries[0])  # the wanted one first, by the helper itself
    assert len({r[0] for r in rows}) <= 2
    assert all(claims.is_done(jit._key(e)) for e in entries)
    probe = (
        "from pathlib import Path; from pacavatar import jit; "
        f"print(len(jit.cold_kernels(jit.load_kernel_list(Path({str(tmp_path / 'three.json')!r})))))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe],
        env=dict(env, PACAVATAR_JIT_CLAIMS=""),
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    ).stdout
    assert out.split() == ["0"]


class _FakeKernel:
    def __init__(self, name: str) -> None:
        self.py_func = SimpleNamespace(__module__="pacavatar.fake", __qualname__=name)


def test_a_kernel_first_called_on_another_thread_during_a_compilation_is_recorded():
    """``--record``'s wrapper counts nesting per thread: a kernel the camera's thread first calls
    while the main thread compiles is a top-level one (a shared counter took it for a callee)."""
    import threading
    import time

    inner = _FakeKernel("callee")
    started = threading.Event()

    def orig(disp, sig):
        if disp.py_func.__qualname__ == "slow":
            started.set()
            hook(inner, sig)  # a callee compiled inside: not listed
            time.sleep(0.3)
        return None

    hook, order = jit._first_use_recorder(orig)
    slow, other = _FakeKernel("slow"), _FakeKernel("other")
    t = threading.Thread(target=hook, args=(slow, ()))
    t.start()
    assert started.wait(5)
    hook(other, ())  # on this thread, while "slow" compiles on the other
    t.join()
    assert order == [slow, other]
