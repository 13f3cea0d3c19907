"""MAVLink mission commands (MAV_CMD) and frames (MAV_FRAME) that FlightMargin knows.

Only the numbers are here; what each one does to the flight path is in
:mod:`app.core.mission.legs`.
"""

from __future__ import annotations

NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TURNS = 18
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_LOITER_TO_ALT = 31
NAV_SPLINE_WAYPOINT = 82
NAV_VTOL_TAKEOFF = 84
NAV_VTOL_LAND = 85
NAV_DELAY = 93
CONDITION_DELAY = 112
CONDITION_CHANGE_ALT = 113
CONDITION_DISTANCE = 114
CONDITION_YAW = 115
DO_JUMP = 177
DO_CHANGE_SPEED = 178

#: Commands with a position the vehicle flies to.
POSITIONAL = frozenset(
    {
        NAV_WAYPOINT,
        NAV_LOITER_UNLIM,
        NAV_LOITER_TURNS,
        NAV_LOITER_TIME,
        NAV_LAND,
        NAV_TAKEOFF,
        NAV_LOITER_TO_ALT,
        NAV_SPLINE_WAYPOINT,
        NAV_VTOL_TAKEOFF,
        NAV_VTOL_LAND,
    }
)

#: Navigation commands: they move the vehicle or hold it (a mission needs at least one).
NAVIGATION = POSITIONAL | {NAV_RETURN_TO_LAUNCH, NAV_DELAY}

#: Commands that change timing or speed without a position.
TIMING = frozenset({CONDITION_DELAY, DO_CHANGE_SPEED, DO_JUMP})

#: Commands known to have no effect on the path: kept in the mission and ignored.
NO_PATH_EFFECT = frozenset(
    {
        CONDITION_CHANGE_ALT,
        CONDITION_DISTANCE,
        CONDITION_YAW,
        176,  # DO_SET_MODE
        179,  # DO_SET_HOME (ignored: home stays the planned home)
        180,  # DO_SET_PARAMETER
        181,  # DO_SET_RELAY
        182,  # DO_REPEAT_RELAY
        183,  # DO_SET_SERVO
        184,  # DO_REPEAT_SERVO
        189,  # DO_LAND_START
        191,  # DO_GO_AROUND
        194,  # DO_SET_REVERSE
        195,  # DO_SET_ROI_LOCATION
        196,  # DO_SET_ROI_WPNEXT_OFFSET
        197,  # DO_SET_ROI_NONE
        200,  # DO_CONTROL_VIDEO
        201,  # DO_SET_ROI
        202,  # DO_DIGICAM_CONFIGURE
        203,  # DO_DIGICAM_CONTROL
        204,  # DO_MOUNT_CONFIGURE
        205,  # DO_MOUNT_CONTROL
        206,  # DO_SET_CAM_TRIGG_DIST
        207,  # DO_FENCE_ENABLE
        208,  # DO_PARACHUTE
        210,  # DO_INVERTED_FLIGHT
        211,  # DO_GRIPPER
        212,  # DO_AUTOTUNE_ENABLE
        214,  # DO_SET_CAM_TRIGG_INTERVAL
        220,  # DO_MOUNT_CONTROL_QUAT
        222,  # DO_GUIDED_LIMITS
        223,  # DO_ENGINE_CONTROL
        530,  # SET_CAMERA_MODE
        531,  # SET_CAMERA_ZOOM
        532,  # SET_CAMERA_FOCUS
        1000,  # DO_GIMBAL_MANAGER_PITCHYAW
        1001,  # DO_GIMBAL_MANAGER_CONFIGURE
        2000,  # IMAGE_START_CAPTURE
        2001,  # IMAGE_STOP_CAPTURE
        2003,  # DO_TRIGGER_CONTROL
        2500,  # VIDEO_START_CAPTURE
        2501,  # VIDEO_STOP_CAPTURE
        3000,  # DO_VTOL_TRANSITION (ignored: multirotor only)
        5000,  # NAV_FENCE_RETURN_POINT
    }
)

KNOWN = NAVIGATION | TIMING | NO_PATH_EFFECT

FRAME_GLOBAL = 0
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
FRAME_GLOBAL_TERRAIN_ALT = 10
FRAME_GLOBAL_TERRAIN_ALT_INT = 11

#: The _INT frames carry the same meaning as their float twins.
FRAME_ALIASES = {
    FRAME_GLOBAL_INT: FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT_INT: FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_GLOBAL_TERRAIN_ALT_INT: FRAME_GLOBAL_TERRAIN_ALT,
}
