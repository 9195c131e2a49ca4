"""Scenario files: the packaged courses, and validation errors that name the file and field."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pacavatar.world.scenario import (
    ScenarioError,
    load_scenario,
    parse_scenario,
    scenario_names,
)

from .conftest import base_table, make_scenario

ROBOT_RADIUS_M = 0.17


def test_default_is_packaged_and_named():
    s = load_scenario(None)
    assert s.name == "default"
    assert s.source == "default.toml"
    assert "default" in scenario_names()


def test_default_line_is_a_closed_course_of_the_right_length():
    line = load_scenario(None).line
    assert 14.0 <= line.length_m <= 18.0
    pts = line.points
    steps = np.hypot(*np.diff(np.vstack([pts, pts[:1]]), axis=0).T)
    assert steps.max() < 0.011  # dense, and the closing segment is as short as the others
    assert steps.min() > 0.001


def test_default_line_has_straight_gentle_and_sharp_parts():
    line = load_scenario(None).line
    k = np.abs(line.curvature_1pm)
    ds = 0.01
    straight_m = np.sum(k < 0.05) * ds
    gentle_m = np.sum((k > 0.7) & (k < 1.4)) * ds
    sharp_m = np.sum((k >= 2.4) & (k <= 3.4)) * ds
    assert straight_m > 5.0
    assert gentle_m > 3.0
    assert sharp_m > 0.9  # two 90-degree curves of radius 0.35 m: 2 x 0.55 m
    # count the sharp curves as runs of sharp curvature
    sharp = (k >= 2.4).astype(int)
    runs = np.sum(np.diff(np.concatenate([[sharp[-1]], sharp])) == 1)
    assert 2 <= runs <= 3
    # and the exact curvature agrees with the polyline's own turning
    disc = np.abs(load_scenario(None).line._discrete_curvature())
    assert np.median(np.abs(disc - k)) < 0.05


def test_default_line_clears_walls_and_furniture():
    s = load_scenario(None)
    p = s.line.points
    clearance = s.clearance_m(p[:, 0], p[:, 1])
    assert clearance.min() >= 0.4
    assert np.all(s.inside_room(p[:, 0], p[:, 1]))
    assert not np.any(s.inside_obstacle(p[:, 0], p[:, 1]))
    assert len(s.obstacles) >= 3
    w, h = np.ptp(s.walls, axis=0)
    assert 5.5 <= w <= 6.5 and 4.5 <= h <= 6.0


def test_default_start_is_on_the_line_facing_along_it():
    s = load_scenario(None)
    x, y, th = s.start_xy_theta
    _s, lat, tangent = s.line.project(x, y)
    assert abs(lat) < 1e-6
    assert abs(math.remainder(th - tangent, 2 * math.pi)) < math.radians(1)


def test_default_cliff_spot_is_off_the_line():
    s = load_scenario(None)
    cliffs = [sp for sp in s.spots if sp.kind == "cliff"]
    assert len(cliffs) == 1
    sp = cliffs[0]
    _s, lat, _t = s.line.project(sp.x_m, sp.y_m)
    # a robot centred on the line keeps its cliff sensors (0.155 m out) well off the spot
    assert abs(lat) - sp.radius_m > ROBOT_RADIUS_M + 0.2
    assert s.inside_room(np.array([sp.x_m]), np.array([sp.y_m]))[0]


@pytest.mark.parametrize("name", scenario_names())
def test_every_packaged_scenario_loads_and_its_line_fits(name):
    s = load_scenario(name)
    p = s.line.points
    assert s.clearance_m(p[:, 0], p[:, 1]).min() >= 0.4
    x, y, _th = s.start_xy_theta
    assert abs(s.line.project(x, y)[1]) < 0.05


def test_line_as_points_is_accepted_and_resampled():
    t = base_table()
    t["line"] = {"points": [[8.0, 8.0], [12.0, 8.0], [12.0, 12.0], [8.0, 12.0]], "width_m": 0.04}
    s = parse_scenario(t, source="sq.toml")
    assert s.line.length_m == pytest.approx(16.0)
    assert s.line_width_m == 0.04
    assert s.start_xy_theta == (8.0, 8.0, 0.0)


def test_load_from_a_file(tmp_path: Path):
    src = Path(__file__).resolve().parents[2] / "src/pacavatar/world/scenarios/default.toml"
    f = tmp_path / "mine.toml"
    f.write_text(src.read_text().replace('name = "default"', 'name = "mine"'))
    s = load_scenario(f)
    assert s.name == "mine" and s.source == "mine.toml"
    assert load_scenario(str(f)).line.length_m == pytest.approx(s.line.length_m)


# --- errors ------------------------------------------------------------------------------


def _write(tmp_path: Path, text: str, name: str = "scenario.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


GOOD = Path(__file__).resolve().parents[2] / "src/pacavatar/world/scenarios/default.toml"


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            ("scan_frequency_hz = 7.0", "scan_frequency_hz = 20"),
            "scenario.toml: lidar.scan_frequency_hz = 20 is out of range 5..12",
        ),
        (("width_m = 0.05", 'width_m = "thin"'), "scenario.toml: line.width_m must be a number, got str 'thin'"),
        (('name = "default"\n', ""), "scenario.toml: name is missing"),
        (
            ("radius_m = 0.2\nnote", "radius_m = -0.2\nnote"),
            "scenario.toml: spots[0].radius_m = -0.2 is out of range 0.02..2",
        ),
        (
            ("rgb = [205, 28, 36]", "rgb = [205, 28, 360]"),
            "scenario.toml: line.rgb = [205, 28, 360] is out of range 0..255",
        ),
        (('kind = "cliff"', 'kind = "hole"'), "scenario.toml: spots[0].kind = 'hole' is not one of cliff, wheel_drop"),
        (("noise_sigma_m = 0.01", "noise_sigm = 0.01"), "scenario.toml: unknown config field 'lidar.noise_sigm'"),
        (("{ straight_m = 0.45 },", "{ straight_m = 0.25 },"), "scenario.toml: line.segments do not close"),
        (("width_px = 320", "width_px = 320.5"), "scenario.toml: camera.width_px must be an integer, got float 320.5"),
        (
            ("center = [4.1, 2.0]\nradius_m = 0.2", "center = [4.1, 2.0]\nradius_m = true"),
            "scenario.toml: obstacles[1].radius_m must be a number, got bool True",
        ),
        (
            ("battery_start_voltage_v = 16.0", "battery_start_voltage_v = 30.0"),
            "scenario.toml: robot.battery_start_voltage_v = 30.0 is out of range 12..17",
        ),
    ],
)
def test_bad_files_name_the_field_and_the_file(tmp_path, edit, message):
    old, new = edit
    text = GOOD.read_text()
    assert old in text
    with pytest.raises(ScenarioError) as exc:
        load_scenario(_write(tmp_path, text.replace(old, new, 1)))
    msg = str(exc.value)
    assert msg.startswith(message)
    assert "\n" not in msg
    assert isinstance(exc.value, ValueError)


def test_malformed_toml_is_a_scenario_error(tmp_path):
    with pytest.raises(ScenarioError, match=r"^broken\.toml: malformed TOML: .*line 2"):
        load_scenario(_write(tmp_path, 'name = "x"\n[room\nwalls = 3\n', "broken.toml"))


def test_missing_file_and_unknown_packaged_name():
    with pytest.raises(ScenarioError, match="nope.toml: cannot read"):
        load_scenario("/nonexistent/nope.toml")
    with pytest.raises(ScenarioError, match="no such packaged scenario"):
        load_scenario("no_such_course")


def test_cross_field_checks():
    with pytest.raises(ScenarioError, match="test.toml: start .* is outside room.walls"):
        make_scenario(start={"x_m": 30.0, "y_m": 1.0, "theta_deg": 0.0})
    with pytest.raises(ScenarioError, match="start .* is inside an obstacle"):
        make_scenario(
            start={"x_m": 5.0, "y_m": 5.0, "theta_deg": 0.0},
            obstacles=[{"kind": "circle", "center": [5.0, 5.0], "radius_m": 0.5}],
        )
    with pytest.raises(ScenarioError, match="range_min_m = 1 must be below"):
        make_scenario(lidar={"range_min_m": 1.0, "range_max_m": 1.0})
    with pytest.raises(ScenarioError, match="line point .* is outside room.walls"):
        make_scenario(line={"start": [1.0, 5.0, 90.0], "segments": [{"arc_radius_m": 2.0, "arc_angle_deg": 360.0}]})
    with pytest.raises(ScenarioError, match="line needs exactly one of points or segments"):
        make_scenario(line={"points": [[1.0, 1.0], [2.0, 1.0], [2.0, 2.0]]})
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.kind is missing"):
        make_scenario(obstacles=[{"center": [5.0, 5.0], "radius_m": 0.5}])


# --- robustness: any damage to a valid table gives a Scenario or a ScenarioError ------------

import tomllib  # noqa: E402

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_DEFAULT_TABLE = tomllib.loads(GOOD.read_text())

_values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True),
    st.text(max_size=5),
    st.lists(st.floats(-10, 10), max_size=4),
    st.lists(st.lists(st.floats(-10, 10), min_size=2, max_size=2), max_size=5),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)


def _paths(node, prefix=()):
    """Every (path, value) in a nested table of dicts and lists."""
    yield prefix, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


_ALL_PATHS = [p for p, _ in _paths(_DEFAULT_TABLE) if p]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(_ALL_PATHS), st.one_of(st.just("delete"), _values)), min_size=1, max_size=3))
def test_damaged_tables_raise_only_scenario_errors(edits):
    import copy

    t = copy.deepcopy(_DEFAULT_TABLE)
    for path, new in edits:
        node = t
        try:
            for k in path[:-1]:
                node = node[k]
            if new == "delete":
                del node[path[-1]]
            else:
                node[path[-1]] = new
        except (KeyError, IndexError, TypeError):
            continue  # an earlier edit removed or replaced this path
    try:
        s = parse_scenario(t, source="fuzz.toml")
    except ScenarioError as exc:
        msg = str(exc)
        assert msg.startswith("fuzz.toml: ") and "\n" not in msg
    else:
        assert s.line.length_m > 0
