"""Shared helpers of the clinic tests: synthetic sessions with known truth."""

import numpy as np
import pytest

from pacavatar.clinic.assessment import SessionData


def synthetic_session(
    seed: int = 0,
    drive_s: float = 120.0,
    tremor_hz: float = 0.0,
    tremor_amp_m: float = 0.0,
    reaction_s: float = 0.3,
    tau_s: float = 0.25,
    rom=(0.09, 0.06, 0.08, 0.07),  # forward, back, left, right
    sway_m: float = 0.0005,
    holds: int = 1,
    crosstalk_y_m: float = 0.0,
    return_tau_s: float | None = None,
    sway_ou_m: float = 0.0,
) -> SessionData:
    """A CoG trace at 100 Hz with the session's phases: neutral, the four cued leans (dead time then
    a first-order approach) ``holds`` times (each round after the first starts with a neutral
    hold, as the session's script), then driving with a 1/f^2-like voluntary movement and an
    optional tremor. ``crosstalk_y_m``: a full lateral lean also moves the measured y by this much
    (a mattress that is not separable); ``return_tau_s``: the time constant of every movement back
    toward x = 0 from the right (a slow side); ``sway_m`` white, ``sway_ou_m`` slow
    (Ornstein-Uhlenbeck, 1.5 s) postural sway."""
    rng = np.random.default_rng(seed)
    fs = 100.0
    phases = [(0.0, "empty", 1.0), (1.0, "neutral", 4.0)]
    t = 5.0
    for k in range(holds):
        if k > 0:
            phases.append((t, "neutral", 4.0))
            t += 4.0
        for p in ("forward", "back", "left", "right"):
            phases.append((t, p, 2.5))
            t += 2.5
    t += 1.0
    phases.append((t, "drive", drive_s))
    end = t + drive_s
    ts = np.arange(1.0, end, 1 / fs)
    target = {
        "neutral": (0, 0),
        "forward": (0, rom[0]),
        "back": (0, -rom[1]),
        "left": (-rom[2], 0),
        "right": (rom[3], 0),
    }
    cmd = np.zeros((len(ts), 2))
    for t0, p, _dur in phases[1:-1]:
        m = ts >= t0 + reaction_s  # every cue, neutral too, is acted on after the reaction time
        cmd[m] = target[p]
    settle = phases[-2][0] + phases[-2][2] + reaction_s
    cmd[ts >= settle] = 0.0
    drive = ts >= t
    # voluntary steering: low-pass filtered noise (a falling, 1/f^2-like spectrum)
    steer = np.cumsum(rng.normal(0, 1, (drive.sum(), 2)), axis=0) * 0.0015
    steer -= np.convolve(steer[:, 0], np.ones(300) / 300, mode="same")[:, None] * 0 + steer.mean(0)
    cmd[drive] = np.clip(steer, -0.05, 0.05)
    pos = np.zeros_like(cmd)
    a = np.exp(-1 / fs / tau_s)
    a_ret = a if return_tau_s is None else np.exp(-1 / fs / return_tau_s)
    for i in range(1, len(ts)):
        ax = a_ret if cmd[i, 0] < pos[i - 1, 0] and pos[i - 1, 0] > 0 else a
        pos[i, 0] = ax * pos[i - 1, 0] + (1 - ax) * cmd[i, 0]
        pos[i, 1] = a * pos[i - 1, 1] + (1 - a) * cmd[i, 1]
    if crosstalk_y_m:
        lat = np.where(pos[:, 0] >= 0, pos[:, 0] / rom[3], -pos[:, 0] / rom[2])
        pos[:, 1] += crosstalk_y_m * np.where(drive, 0.0, lat)
    pos += rng.normal(0, sway_m, pos.shape)
    if sway_ou_m > 0:
        b = np.exp(-1 / fs / 1.5)
        sway = np.zeros_like(pos)
        noise = rng.standard_normal(pos.shape) * sway_ou_m * np.sqrt(1 - b * b)
        for i in range(1, len(ts)):
            sway[i] = b * sway[i - 1] + noise[i]
        pos += sway
    if tremor_amp_m > 0:
        ph = 2 * np.pi * tremor_hz * ts + np.cumsum(rng.normal(0, np.sqrt(2 * np.pi * 0.2 / fs), len(ts)))
        pos[:, 0] += tremor_amp_m * np.cos(0.6) * np.sin(ph)
        pos[:, 1] += tremor_amp_m * np.sin(0.6) * np.sin(ph)
    cog = np.column_stack([ts, pos[:, 0], pos[:, 1] + 0.03, np.zeros(len(ts)), np.zeros(len(ts)), np.ones(len(ts))])
    return SessionData(cog=cog, phases=phases)


@pytest.fixture
def make_session():
    return synthetic_session


# -- a throwaway PostgreSQL server (tests/_postgres.py), once per test session ----------------------
@pytest.fixture(scope="session")
def postgres():
    """The server, or a skip naming what is missing; in CI (``CI`` or ``PACAVATAR_REQUIRE_POSTGRES``)
    a failure instead, so the PostgreSQL tests can never quietly stop running there."""
    import _postgres

    reason = _postgres.unavailable()
    if reason is not None:
        if _postgres.required():
            pytest.fail(f"PostgreSQL is required here (CI): {reason}")
        pytest.skip(reason)
    with _postgres.PostgresServer() as server:
        yield server


@pytest.fixture
def pg_url(postgres, request):
    """A new empty database on the session's server (one per test: nothing leaks between tests)."""
    import re
    import secrets

    name = re.sub(r"[^a-z0-9_]", "_", request.node.name.lower())[:40] + "_" + secrets.token_hex(3)
    return postgres.create_database(name)


@pytest.fixture(params=["sqlite", "postgresql"])
def any_db_url(request, tmp_path):
    """A new empty database, on SQLite and on the throwaway PostgreSQL server: a test of what both
    must do alike is written once."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'c.db'}"
    return request.getfixturevalue("pg_url")
