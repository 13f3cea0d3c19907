"""The one mission model that every parser produces.

Positions are WGS-84 degrees; altitudes are metres above the home position
(``alt_rel_m``), whatever frame the file used: the parsers convert AMSL items using the
home altitude and warn where they cannot (terrain frame). Speeds are m/s.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class HomePosition:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float | None = None
    """Home altitude above mean sea level, when the file gives one."""


@dataclass(frozen=True)
class MissionItem:
    """One MAVLink mission item (MAV_CMD) as planned.

    ``source_index`` is where the item stands in the file (for error messages and for the
    per-waypoint table); after DO_JUMP unrolling several items share one source index.
    """

    source_index: int
    command: int
    frame: int
    params: tuple[float, float, float, float]
    lat_deg: float
    lon_deg: float
    alt_rel_m: float
    autocontinue: bool = True


@dataclass(frozen=True)
class Mission:
    """A parsed mission, ready for the velocity profile.

    Attributes
    ----------
    home : HomePosition
    items : tuple of MissionItem
        Ordered, with DO_JUMP already unrolled and lat=lon=0 positions filled in.
    cruise_speed_mps, hover_speed_mps : float or None
        Speeds stored in the plan, if any; otherwise the vehicle profile decides.
    source : str
        File name or origin, for messages.
    warnings : tuple of str
        Everything the parser noticed and handled (unknown commands, terrain frames...).
    file_format : str
        ``"qgc-plan"``, ``"qgc-wpl"``, ``"mavlink-items"`` or ``"native"``.
    firmware : str
        ``"px4"``, ``"ardupilot"`` or ``""`` when the file does not say.
    n_file_items : int
        Items as stored in the file (complex items expanded, DO_JUMP not unrolled).
    jumps_unrolled : int
        How many DO_JUMP jumps were executed while unrolling.

    Notes
    -----
    ``MissionItem.source_index`` is the item's sequence number with the home position as
    0 (first item = 1): the QGroundControl ``doJumpId`` and the ``QGC WPL`` row number,
    which is also ArduPilot's MAVLink ``seq``. PX4 stores no home item, so its
    ``MISSION_CURRENT.seq`` is ``source_index - 1``.
    """

    home: HomePosition
    items: tuple[MissionItem, ...]
    cruise_speed_mps: float | None = None
    hover_speed_mps: float | None = None
    source: str = ""
    warnings: tuple[str, ...] = field(default_factory=tuple)
    file_format: str = ""
    firmware: str = ""
    n_file_items: int = 0
    jumps_unrolled: int = 0
