"""What the columns of a run's ``history.csv`` hold: the quantity and unit of each column by
its name (monitors, clamp loads, drive torques, a dynamic frame's state, the system's
angular momentum and energy). A leaf module: the reports read it without the physics."""

from __future__ import annotations

COMPONENTS = ("F1", "F2", "F3", "M1", "M2", "M3")   # a panel's clamp load columns

UNITS = {"displacement": "m", "clamp force": "N", "clamp moment": "N m", "drive torque": "N m",
         "hinge angle": "rad", "hinge rate": "rad/s", "hinge acceleration": "rad/s^2",
         "body rate": "rad/s", "body acceleration": "rad/s^2", "attitude": "-",
         "position": "m", "velocity": "m/s", "acceleration": "m/s^2",
         "angular momentum": "N m s", "energy": "J"}
LOAD_QUANTITIES = ("clamp force", "clamp moment", "drive torque")
# the columns of a dynamic frame (``carrier.state_columns``) and of the system (momentum),
# by their name after the frame's: FRAME.theta, FRAME.omega1, ..., system.H1
_CARRIER = {"theta": "hinge angle", "theta_dot": "hinge rate", "theta_ddot": "hinge acceleration",
            "omega": "body rate", "alpha": "body acceleration", "q": "attitude", "x": "position",
            "v": "velocity", "vdot": "acceleration", "H": "angular momentum",
            "energy": "energy"}
CARRIER_QUANTITIES = tuple(dict.fromkeys(_CARRIER.values()))


def column_quantity(name: str) -> str:
    """What a history column holds: a key of ``UNITS``. Monitors and clamp loads have three
    dotted parts (PANEL.MONITOR.u1, PANEL.clamp.F1); a frame's own columns two."""
    parts = name.split(".")
    if len(parts) == 2:
        if parts[1] == "torque":
            return "drive torque"
        return _CARRIER.get(parts[1].rstrip("0123456789"), "displacement")
    if ".clamp.F" in name:
        return "clamp force"
    return "clamp moment" if ".clamp.M" in name else "displacement"
