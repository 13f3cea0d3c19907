"""Random "corner" missions: polylines with every turn angle, for flight-time fitting.

The validation mission (:func:`app.sim.training.validation_mission`) turns only by 180
degrees, and the training flights mostly stop at every waypoint, so neither shows how a
vehicle slows at corners. These missions do: a takeoff, ``n_waypoints`` waypoints whose
turn angles are spread over 0-150 degrees, leg lengths 15-70 m, a few altitude changes,
one speed per mission (DO_CHANGE_SPEED), sometimes a hold, and a landing at home (RTL).
"""

from __future__ import annotations

import math

import numpy as np

from app.core.mission import commands as cmd
from app.core.mission.model import HomePosition, Mission
from app.core.mission.parse import mission_from_items
from app.sim.training import PAPER_SITE, _Builder


def corner_mission(
    rng: np.random.Generator,
    *,
    n_waypoints: int = 14,
    speed_mps: float | None = None,
    home: HomePosition = PAPER_SITE,
) -> Mission:
    """A random polyline mission (see the module notes).

    Parameters
    ----------
    rng : np.random.Generator
    n_waypoints : int
        Waypoints after the takeoff.
    speed_mps : float, optional
        Horizontal speed; default drawn from 3-9 m/s.
    """
    if n_waypoints < 2:
        raise ValueError("a corner mission needs at least 2 waypoints")
    b = _Builder(home)
    alt = float(rng.uniform(10.0, 20.0))
    b.add(cmd.NAV_TAKEOFF, alt=alt)
    v = float(rng.uniform(3.0, 9.0)) if speed_mps is None else float(speed_mps)
    b.speed(1, v)
    n = e = 0.0
    heading = float(rng.uniform(0, 2 * math.pi))
    # Turn angles stratified over 0-150 degrees so every fit sees the whole range.
    turns = rng.permutation(np.linspace(0.0, 150.0, n_waypoints)) + rng.uniform(-5, 5, n_waypoints)
    for k in range(n_waypoints):
        d = float(rng.uniform(15.0, 70.0))
        if k:
            heading += math.radians(float(np.clip(turns[k], 0.0, 175.0))) * rng.choice([-1, 1])
        n, e = n + d * math.cos(heading), e + d * math.sin(heading)
        if rng.random() < 0.2:
            alt = float(np.clip(alt + rng.uniform(-8, 8), 6.0, 40.0))
        hold = float(rng.uniform(2.0, 6.0)) if rng.random() < 0.1 else 0.0
        b.add(cmd.NAV_WAYPOINT, n, e, alt, params=(hold, 0.0, 0.0, 0.0))
    b.add(cmd.NAV_RETURN_TO_LAUNCH)
    return mission_from_items(b.items, home, source=f"corner-{n_waypoints}wp-{v:.1f}mps")
