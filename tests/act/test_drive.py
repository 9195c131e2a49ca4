import pytest

from pacavatar.act.drive import DriveConfig, DriveMapper, clamp_pwm, equation1


def test_equation1_right_wheel_first_and_signs():
    # leaning forward drives forward
    assert equation1(0.0, 1.0, 100) == (100.0, 100.0)
    # leaning right turns right: right wheel back, left wheel forward
    assert equation1(1.0, 0.0, 100) == (-100.0, 100.0)
    # the paper's equation exactly: P_R = a(-cx + cy), P_L = a(cx + cy)
    assert equation1(0.3, 0.5, 10) == pytest.approx((10 * (-0.3 + 0.5), 10 * (0.3 + 0.5)))


def test_clamp_to_255():
    assert clamp_pwm(300.4) == 255
    assert clamp_pwm(-999) == -255
    assert clamp_pwm(12.6) == 13


def test_mapper_clamps_to_speed_limit_and_sequences():
    m = DriveMapper(DriveConfig(alpha_pwm=200, max_pwm=150, turn_scale=1.0))
    a = m.command(0.0, 1.0, 1.0)
    b = m.command(0.02, 0.0, 0.0)
    assert (a.right_pwm, a.left_pwm) == (0, 150)
    assert (b.right_pwm, b.left_pwm) == (0, 0)
    assert b.seq == a.seq + 1


def test_invert_is_the_inverse():
    m = DriveMapper(DriveConfig(alpha_pwm=90, turn_scale=0.8, max_pwm=255))
    nx, ny = m.invert(-20.0, 60.0)
    c = m.command(0.0, nx, ny)
    assert (c.right_pwm, c.left_pwm) == (-20, 60)


def test_bad_config():
    with pytest.raises(ValueError):
        DriveConfig(max_pwm=300)
