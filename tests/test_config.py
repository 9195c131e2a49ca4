import tomllib

import pytest

from pacavatar.config import ConfigError, SystemConfig, from_dict, load_config, to_toml


def test_defaults_roundtrip_through_toml():
    c = SystemConfig()
    assert from_dict(SystemConfig, tomllib.loads(to_toml(c))) == c


def test_overrides_and_file(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[drive]\nalpha_pwm = 70\n[session]\nseed = 4\n")
    c = load_config(f, {"session": {"duration_s": 10.0}})
    assert c.drive.alpha_pwm == 70.0 and c.session.seed == 4 and c.session.duration_s == 10.0


@pytest.mark.parametrize(
    "data,field",
    [
        ({"drive": {"alpha": 1}}, "drive.alpha"),
        ({"nosuch": {}}, "nosuch"),
        ({"drive": {"max_pwm": "x"}}, "drive.max_pwm"),
        ({"drive": {"max_pwm": 999}}, "max_pwm"),
        ({"session": {"mat_rate_hz": 500.0}}, "mat_rate_hz"),
        ({"session": {"devices": "real"}}, "devices"),
        ({"session": {"record_camera": 1}}, "record_camera"),
        ({"session": {"repeat": -1}}, "session.repeat"),
        ({"session": {"repeat": "again"}}, "session.repeat"),
        ({"session": {"repeat": 1.5}}, "session.repeat"),
    ],
)
def test_bad_values_name_the_field(data, field):
    with pytest.raises(ConfigError, match=field):
        from_dict(SystemConfig, data)


def test_malformed_toml(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[drive\nalpha_pwm = ")
    with pytest.raises(ConfigError, match="bad.toml"):
        load_config(f)


def test_repeat_is_the_session_of_the_same_person_and_defaults_to_the_first():
    assert SystemConfig().session.repeat == 0
    assert from_dict(SystemConfig, {"session": {"repeat": 2}}).session.repeat == 2


@pytest.mark.parametrize("content, says", [(b"a = [", "not valid TOML"), (b"\xff\xfe\x00", "not a text (TOML) file")])
def test_a_bad_config_file_is_one_line_naming_it_for_both_programs(tmp_path, content, says) -> None:
    from pacavatar.nodes.live_config import OperatorLiveConfig, load_live_config

    bad = tmp_path / "bad.toml"
    bad.write_bytes(content)
    for load in (lambda: load_config(bad), lambda: load_live_config(OperatorLiveConfig, bad, {}, "operator")):
        with pytest.raises(ConfigError) as err:
            load()
        assert str(err.value).startswith(f"{bad}: {says}") and "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="cannot read config"):
        load_live_config(OperatorLiveConfig, tmp_path / "missing.toml", {}, "operator")
