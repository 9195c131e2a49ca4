from _fakes import OneFrameMat
from pacavatar.devices.belt.base import NullBelt
from pacavatar.nodes.operator import OperatorNode
from pacavatar.perceive.pressure import MatCalibration, OperatorCalibration


def test_a_saved_calibration_is_used_without_calibrating_again():
    out = []
    node = OperatorNode(OneFrameMat(), NullBelt(), lambda topic, msg: out.append((topic, msg)), lambda: 1.0)
    op = OperatorCalibration(
        neutral_x_m=0.0,
        neutral_y_m=0.0,
        range_right_m=0.45,
        range_left_m=0.1,
        range_forward_m=0.45,
        range_back_m=0.1,
        dead_zone=0.0,
    )
    node.load_calibration(MatCalibration(curve="linear"), op)
    node.begin_phase("drive", 10.0)  # no calibration phases ran: the loaded one stands
    node.tick_mat()
    cog = node.last_cog
    assert node.calibration is op
    assert cog.valid and abs(cog.nx - 0.5) < 1e-9 and abs(cog.ny - 0.5) < 1e-9
