"""Every topic (bus key expression) in one place.

Topics are relative; a live bus puts them under ``pacavatar/<avatar-id>/`` (``key_expr``), the
recorder writes them with a leading ``/`` (``mcap_topic``) as Foxglove users expect.
"""

from __future__ import annotations

__all__ = ["TOPICS", "key_expr", "mcap_topic"]

MAT_PRESSURE = "mat/pressure"
OPERATOR_COG = "operator/cog"
OPERATOR_SENSITIVITY = "operator/sensitivity"
OPERATOR_GAZE = "operator/gaze"
BASE_CMD = "base/cmd"  # what the operator asked for
BASE_CMD_SENT = "base/cmd_sent"  # what the safety layer let through to the wheels
BASE_STATE = "base/state"
BASE_ODOM = "base/odom"
WORLD_POSE = "world/pose"  # ground truth (simulation only)
LIDAR_SCAN = "lidar/scan"
CAMERA_IMAGE = "camera/image"
BELT_PATTERN = "belt/pattern"
LINE_OBSERVATION = "line/observation"
SLAM_POSE = "slam/pose"
SLAM_MAP = "slam/map"
COGNITION_GRAPH = "cognition/graph"  # the perceptual GNG and attentional points, ~1 Hz (msgs.PerceptualGraph)
OPERATOR_WAYPOINT = "operator/waypoint"  # the waypoint mode's state, goal and planned path (act/waypoint.py)
SLAM_PRIOR = "slam/prior"  # operator -> robot: the saved map of the operator's model, to relocalise in
EVENTS = "events"
TF = "tf"
CONTROL = "control"  # arm / disarm requests
ALIVE = "alive"  # liveliness tokens: alive/robot, alive/operator
LINK_STATUS = "robot/status"  # the robot's safety state and link view, 10 Hz
ROBOT_ASSIST = "robot/assist"  # obstacle assistance: level, state, clearance, bearing, minimum clearance
TIME_PING = "link/ping"  # operator -> robot: {"t_op_s", "n"}
TIME_PONG = "link/pong"  # robot -> operator: {"t_op_s", "n", "t_robot_s"}

TOPICS = (
    MAT_PRESSURE,
    OPERATOR_COG,
    OPERATOR_SENSITIVITY,
    OPERATOR_GAZE,
    BASE_CMD,
    BASE_CMD_SENT,
    BASE_STATE,
    BASE_ODOM,
    WORLD_POSE,
    LIDAR_SCAN,
    CAMERA_IMAGE,
    BELT_PATTERN,
    LINE_OBSERVATION,
    SLAM_POSE,
    SLAM_MAP,
    COGNITION_GRAPH,
    OPERATOR_WAYPOINT,
    SLAM_PRIOR,
    EVENTS,
    TF,
    CONTROL,
    LINK_STATUS,
    ROBOT_ASSIST,
    TIME_PING,
    TIME_PONG,
)


def key_expr(avatar_id: str, topic: str) -> str:
    """The Zenoh key expression of a topic for one avatar."""
    if "/" in avatar_id or "*" in avatar_id or not avatar_id:
        raise ValueError(f"avatar id {avatar_id!r} must be a non-empty name without '/' or '*'")
    return f"pacavatar/{avatar_id}/{topic}"


def mcap_topic(topic: str) -> str:
    return "/" + topic
