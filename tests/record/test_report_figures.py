"""The report's figure jobs: drawn in a forked worker they give the same figures, in order, as
drawn here; a worker that fails costs nothing but time (its figures are drawn here)."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from pacavatar.record import report

PARENT = os.getpid()


def _job(k: int):
    def job(result, plt_):
        fig, ax = plt_.subplots(figsize=(3, 2))
        ax.plot([0, 1, 2], [result["y"], k, -k])
        ax.set_title(f"job {k}")
        return [(f"{k} drawn in {'child' if os.getpid() != PARENT else 'parent'}", report.png(fig))]

    return job


def _fails_in_child(result, plt_):
    if os.getpid() != PARENT:
        raise RuntimeError("worker broke")
    fig, ax = plt_.subplots(figsize=(3, 2))
    ax.plot([0, 1], [1, 0])
    return [("fallback", report.png(fig))]


def test_forked_worker_draws_the_same_figures_in_order(monkeypatch):
    monkeypatch.setattr(report, "_can_fork", lambda: True)
    jobs = [_job(k) for k in range(4)]
    serial = report.draw_figures({"y": 3}, jobs, plt, parallel=False)
    forked = report.draw_figures({"y": 3}, jobs, plt, parallel=True, child_from=2)
    assert [t for t, _ in serial] == [f"{k} drawn in parent" for k in range(4)]
    assert [t for t, _ in forked] == ["0 drawn in parent", "1 drawn in parent", "2 drawn in child", "3 drawn in child"]
    assert [b for _, b in forked] == [b for _, b in serial]  # the same PNG bytes from either process
    assert report._FORK_JOBS is None  # nothing of the result stays referenced


def test_a_failing_worker_falls_back_to_drawing_here(monkeypatch, caplog):
    monkeypatch.setattr(report, "_can_fork", lambda: True)
    out = report.draw_figures({"y": 1}, [_job(0), _fails_in_child, _job(2)], plt, parallel=True, child_from=1)
    assert [t for t, _ in out] == ["0 drawn in parent", "fallback", "2 drawn in parent"]
    assert "figure worker failed" in caplog.text


def test_fixed_layout_leaves_room_for_a_colour_bar():
    fig, ax = plt.subplots(figsize=(7, 6))
    plain = fig.subplotpars.right
    report.fixed_layout(fig)
    no_bar = fig.subplotpars.right
    im = ax.imshow([[0, 1], [1, 0]])
    fig.colorbar(im, ax=ax, label="time [s]")
    report.fixed_layout(fig)
    assert fig.subplotpars.right < no_bar <= max(plain, no_bar)
    plt.close(fig)


def test_fork_only_beside_daemon_threads(monkeypatch):
    import threading

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1})
    assert report._can_fork()
    release = threading.Event()
    for daemon in (True, False):
        t = threading.Thread(target=release.wait, daemon=daemon)
        t.start()
        try:
            assert report._can_fork() is daemon  # a non-daemon thread might hold a lock the worker needs
        finally:
            release.set()
            t.join()
        release.clear()
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    assert not report._can_fork()  # no second core: nothing to gain


def test_the_worker_ends_even_where_the_parent_ignores_sigterm(monkeypatch):
    """A program that handles SIGTERM for its own clean shutdown (the live programs do) forks the
    worker with that handler: the worker still ends, and none is left behind (a multiprocessing
    Pool's terminate() waited forever on such a worker inside a pytest-xdist worker)."""
    import multiprocessing
    import signal

    monkeypatch.setattr(report, "_can_fork", lambda: True)
    old = signal.signal(signal.SIGTERM, lambda *_: None)
    try:
        out = report.draw_figures({"y": 2}, [_job(k) for k in range(3)], plt, parallel=True, child_from=1)
    finally:
        signal.signal(signal.SIGTERM, old)
    assert [t for t, _ in out] == ["0 drawn in parent", "1 drawn in child", "2 drawn in child"]
    assert multiprocessing.active_children() == []


def test_the_fast_settings_change_no_pixel_of_a_titled_figure():
    """``FAST_RC`` turns off the title's auto-placement: for axes like the report's (tick labels
    below, no offset text) the PNG is the same bytes."""

    def draw():
        fig, axs = plt.subplots(1, 2, figsize=(5, 2.5))
        axs[0].plot([0, 60, 180], [0.0, -4.0, 7.5])
        axs[0].set_title("Lateral deviation from the line")
        axs[1].semilogy([0.5, 5, 15], [1e-6, 1e-3, 1e-5])
        axs[1].twinx().plot([0, 1], [3, 40], "g--")
        axs[1].set_title("Spectrum")
        return report.png(fig)

    default = draw()
    with matplotlib.rc_context(report.FAST_RC):
        fast = draw()
    assert fast == default


def test_the_heap_is_frozen_only_while_the_figures_are_drawn():
    import gc

    before = gc.get_freeze_count()
    with report._frozen_heap():
        assert gc.get_freeze_count() > before
    assert gc.get_freeze_count() == before
