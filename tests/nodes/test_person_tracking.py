"""The simulated person's line tracking done where the camera frame is made (the pipelined camera's
thread): the session it drives is the session of the tracking done on receipt, bit for bit."""

import hashlib
from collections import defaultdict

import pytest
from mcap.reader import make_reader

from pacavatar.config import SessionConfig, SystemConfig
from pacavatar.nodes.assembly import PersonAtDisplay
from pacavatar.nodes.session import Session


def _digest(path):
    per = defaultdict(hashlib.sha256)
    with open(path, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages(log_time_order=True):
            per[channel.topic].update(message.log_time.to_bytes(8, "little") + message.data)
    return {k: v.hexdigest() for k, v in per.items()}


def _session(tmp_path, name, threads):
    cfg = SystemConfig(session=SessionConfig(duration_s=8.0, seed=6, devices="sim", threads=threads))
    s = Session(cfg, mcap_path=tmp_path / f"{name}.mcap")
    s.run()
    return s.operator_side.person, _digest(tmp_path / f"{name}.mcap")


@pytest.mark.slow
def test_tracking_on_the_camera_thread_drives_the_same_session(tmp_path, monkeypatch):
    ahead, d_ahead = _session(tmp_path, "ahead", threads=2)
    inline1, d_inline1 = _session(tmp_path, "inline1", threads=1)  # made by read(): tracked there too
    monkeypatch.setattr(PersonAtDisplay, "prepare", lambda self, frame: None)
    on_receipt, d_on_receipt = _session(tmp_path, "on_receipt", threads=2)
    assert ahead.tracked_ahead >= 100 and inline1.tracked_ahead >= 100  # 15 Hz for 8 s, all but the first
    assert on_receipt.tracked_ahead == 0
    assert d_ahead == d_on_receipt == d_inline1
