"""The background compilation of a session's numba kernels (pacavatar/jit.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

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
    monkeypatch.setattr(jit, "_helper", None)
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


_QUEUE_PROBE = """
import json, subprocess, sys, time
from pathlib import Path
from pacavatar import jit
entries = jit.load_kernel_list(Path(sys.argv[1]))
claims = jit._Claims(sys.argv[2])
held = jit._key(entries[0])
assert claims.take(held)  # the helper holds the first kernel and never finishes it, then ends
disp = jit._dispatcher(entries[0])  # imported before the (fake) helper starts: its seconds are all waiting
helper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(float(__import__('sys').argv[1]))",
                           sys.argv[3]])
side = jit._SessionSide(entries, claims, helper)
t0 = time.monotonic()
disp.compile(jit._signatures(entries[0])[0])
print(json.dumps({"stolen": side.stolen, "waited_s": side.waited_s,
                  "second_claimed": (claims.folder / (jit._key(entries[1]) + ".claim")).exists(),
                  "compiled": len(disp.overloads)}))
side.uninstall()
"""


@pytest.mark.slow
def test_the_session_compiles_the_next_free_kernel_while_the_helper_holds_one(tmp_path):
    """The session needs a kernel the helper holds: it compiles the next free one meanwhile (and
    claims it, so the helper skips it), waits while the helper lives, then has its kernel."""
    names = ("_hash01", "project_on_closed_polyline")
    entries = [next(e for e in jit.load_kernel_list() if e["qualname"] == n) for n in names]
    (tmp_path / "two.json").write_text(json.dumps({"kernels": entries}))
    (tmp_path / "claims").mkdir()
    out = _run_args(_QUEUE_PROBE, tmp_path / "cache", [str(tmp_path / "two.json"), str(tmp_path / "claims"), "2"])
    r = json.loads(out.strip().splitlines()[-1])
    assert r["stolen"] == ["pacavatar.world.geometry.project_on_closed_polyline"]
    assert r["second_claimed"] and r["compiled"] == 1
    assert r["waited_s"] > 0.5  # it waited for the (fake) helper holding the kernel until that ended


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
        f"print(len(jit.cold_kernels(jit.load_kernel_list(Path({str(tmp_path / 'one.json')!r})))))"
    )
    assert _run(probe, tmp_path / "cache").split() == ["1"]
    compile_it = (
        "from pathlib import Path; from pacavatar import jit; "
        f"print(len(jit.compile_kernels(jit.load_kernel_list(Path({str(tmp_path / 'one.json')!r})))))"
    )
    assert _run(compile_it, tmp_path / "cache").split() == ["1"]
    assert _run(probe, tmp_path / "cache").split() == ["0"]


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
