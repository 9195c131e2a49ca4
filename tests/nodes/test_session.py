"""The simulated session end to end: determinism, the recording, the line-tracing score."""

import hashlib
from collections import defaultdict

import numpy as np
import pytest
from mcap.reader import make_reader

from pacavatar.bus import keys
from pacavatar.config import SessionConfig, SystemConfig
from pacavatar.nodes.session import Session
from pacavatar.record.reader import read_config, read_messages

STREAMS = [
    keys.MAT_PRESSURE,
    keys.OPERATOR_COG,
    keys.BASE_CMD,
    keys.BASE_CMD_SENT,
    keys.BASE_ODOM,
    keys.BASE_STATE,
    keys.WORLD_POSE,
    keys.LIDAR_SCAN,
    keys.CAMERA_IMAGE,
    keys.BELT_PATTERN,
    keys.EVENTS,
]


def digest(path, until_s=None):
    """Per topic, a hash of every message (its log time and bytes); only those logged before
    ``until_s`` if given (the start of a longer recording, to compare with a shorter run)."""
    per = defaultdict(hashlib.sha256)
    with open(path, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages(log_time_order=True):
            if until_s is not None and message.log_time >= until_s * 1e9:
                continue
            h = per[channel.topic]
            h.update(message.log_time.to_bytes(8, "little"))
            h.update(message.data)
    return {k: v.hexdigest() for k, v in per.items()}


def run(tmp_path, name, **kw):
    cfg = SystemConfig(session=SessionConfig(**kw))
    path = tmp_path / f"{name}.mcap"
    return Session(cfg, mcap_path=path).run(), path


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("short")
    # the default calibration (each lean held twice: 30 s), then 8 s of driving
    return run(tmp, "a", duration_s=38.0, seed=5)


def test_recording_holds_every_stream_and_reads_back(short_run):
    result, path = short_run
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    topics = {c.topic: c for c in summary.channels.values()}
    counts = summary.statistics.channel_message_counts
    for s in STREAMS:
        t = keys.mcap_topic(s)
        assert t in topics, f"{t} missing"
        ch_id = topics[t].id
        assert counts.get(ch_id, 0) > 0, f"{t} empty"
    schemas = {summary.schemas[c.schema_id].name for c in topics.values() if c.schema_id}
    assert {"foxglove.LaserScan", "foxglove.CompressedImage", "foxglove.PoseInFrame"} <= schemas
    # decoded back into the project's messages
    got = defaultdict(list)
    for topic, msg in read_messages(
        path, topics=[keys.LIDAR_SCAN, keys.MAT_PRESSURE, keys.BASE_ODOM, keys.CAMERA_IMAGE]
    ):
        got[topic].append(msg)
    scan = got[keys.LIDAR_SCAN][10]
    assert len(scan.ranges_m) >= 360 and np.isfinite(scan.ranges_m).mean() > 0.8
    assert got[keys.MAT_PRESSURE][0].counts.shape == (16,)
    assert got[keys.CAMERA_IMAGE][0].jpeg[:2] == b"\xff\xd8"
    assert len(got[keys.MAT_PRESSURE]) == pytest.approx(38.0 * 100, abs=5)
    cfg = read_config(path)
    assert cfg["session"]["seed"] == 5


def test_same_seed_same_recording(tmp_path, short_run):
    _, path_a = short_run
    _, path_b = run(tmp_path, "b", duration_s=38.0, seed=5)
    assert digest(path_a) == digest(path_b)


def test_other_seed_other_recording(tmp_path, short_run):
    # the first 6 s of each, so seed 6 needs no 38 s run of its own: a recording's start does not
    # depend on its length (a 6 s run of seed 5 is the 38 s one's first 6 s, checked here, so
    # a difference is the seed's)
    _, path_a = short_run
    _, path_b = run(tmp_path, "b", duration_s=6.0, seed=5)
    _, path_c = run(tmp_path, "c", duration_s=6.0, seed=6)
    da, db, dc = (digest(p, until_s=6.0) for p in (path_a, path_b, path_c))
    assert db == da
    mat = keys.mcap_topic(keys.MAT_PRESSURE)
    assert mat in dc and da[mat] != dc[mat]


def test_calibration_then_arming_then_motion(short_run):
    result, _ = short_run
    kinds = [e.kind for e in result.metrics.events]
    assert "operator.calibrated" in kinds and "safety.armed" in kinds
    assert kinds.index("operator.calibrated") < kinds.index("safety.armed")
    P = result.metrics.pose_array()
    before = P[P[:, 0] < result.metrics.drive_t0]
    after = P[P[:, 0] > result.metrics.drive_t0 + 3]
    assert np.ptp(before[:, 1]) < 1e-6  # the robot does not move while the operator calibrates
    assert np.hypot(after[-1, 1] - after[0, 1], after[-1, 2] - after[0, 2]) > 0.3


@pytest.mark.slow
@pytest.mark.parametrize("seed,devices", [(0, "emulated"), (3, "sim")])
def test_healthy_patient_traces_the_default_course(tmp_path, seed, devices):
    result, _ = run(tmp_path, f"full{seed}", duration_s=180.0, seed=seed, devices=devices)
    s = result.metrics.score
    assert s.within_10cm_pct >= 90.0, s
    assert s.progress_pct >= 80.0, s  # and it really drove the course: most of a lap in 164 s
    assert s.collisions == 0


@pytest.mark.slow
def test_tremor_shows_in_the_session_cog_spectrum(tmp_path):
    result, _ = run(
        tmp_path, "et", duration_s=60.0, seed=1, profile="essential_tremor", devices="sim", record_camera=True
    )
    f, ratio = result.metrics.tremor_peak_hz()
    lo, hi = 4.0, 8.0
    assert lo - 0.5 <= f <= hi + 0.5 and ratio > 20


def test_robot_stops_by_itself_when_the_operator_goes_quiet(tmp_path):
    cfg = SystemConfig(
        session=SessionConfig(calib_lean_holds=1, duration_s=23.0, seed=1, devices="sim", run_cognition=False)
    )
    s = Session(cfg)
    real_tick = s.operator.tick_control
    quiet_from = 20.0

    def tick():
        if s.clock.now() < quiet_from:
            real_tick()

    s.operator.tick_control = tick
    r = s.run()
    sent = np.asarray(r.metrics.cmd_sent, dtype=float)
    moving_before = sent[(sent[:, 0] > 18.0) & (sent[:, 0] < quiet_from)]
    assert np.abs(moving_before[:, 1:]).max() > 0  # it was driving
    after = sent[sent[:, 0] >= quiet_from + 0.3 + 0.02]
    assert len(after) > 50 and not after[:, 1:].any()  # zero PWM from 300 ms after the last command
    stops = [e for e in r.metrics.events if e.kind == "safety.stop"]
    assert stops and quiet_from < stops[0].t_s <= quiet_from + 0.3 + 0.021 and "watchdog" in stops[0].detail


def test_session_survives_corrupted_device_streams_and_counts_drops():
    cfg = SystemConfig(session=SessionConfig(calib_lean_holds=1, duration_s=26.0, seed=2, run_cognition=False))
    s = Session(cfg)
    rng = np.random.default_rng(0)

    def corrupt(data: bytes) -> bytes:
        if s.clock.now() < 1.0:  # let the handshakes through; corrupt the streams
            return data
        b = bytearray(data)
        if rng.random() < 0.05 and b:  # 5 % of chunks: a flipped bit and a burst of garbage
            b[rng.integers(len(b))] ^= 1 << int(rng.integers(8))
            b[rng.integers(len(b)) :] += bytes(rng.integers(0, 256, 7, dtype=np.uint8))
        return bytes(b)

    for name in ("base", "lidar", "mat"):
        s.ports[name].tamper = corrupt
    r = s.run()
    st = r.devices
    base = next(v for k, v in st.items() if k.startswith("base ("))
    lidar = next(v for k, v in st.items() if k.startswith("lidar ("))
    mat = next(v for k, v in st.items() if k.startswith("mat ("))
    assert base["frames_dropped"] > 0 and base["frames_ok"] > 1000
    assert lidar["packets_dropped"] + lidar["headers_rejected"] > 0 and lidar["scans"] > 100
    assert mat["dropped"] > 0 and mat["samples"] > 2000
    # the operator still drove the robot along the line
    assert r.metrics.score.distance_m > 0.5 and r.metrics.score.within_10cm_pct > 90


def test_record_camera_off_leaves_frames_out(tmp_path):
    _, path = run(tmp_path, "nocam", duration_s=3.0, seed=1, devices="sim", record_camera=False, run_cognition=False)
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    counts = summary.statistics.channel_message_counts
    by_topic = {c.topic: counts.get(c.id, 0) for c in summary.channels.values()}
    assert by_topic.get(keys.mcap_topic(keys.CAMERA_IMAGE), 0) == 0
    assert by_topic[keys.mcap_topic(keys.MAT_PRESSURE)] > 200
