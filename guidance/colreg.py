"""Encounter classification by COLREG rules 13–15, seen from the own ship
(docs/equations.md §9b).

Bearings are clockwise from north in {n} (x north, y east): ``bearing(a, b) =
atan2(b_y - a_y, b_x - a_x)``.  At the start of a case, for each target, ``beta`` is the
relative bearing of the target from the own ship's heading and ``alpha`` that of the own ship
from the target's heading, both in ``[0°, 360°)``; the first matching row of
:data:`CLASSES` names the encounter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: the encounter classes, in the order they are tried; ``static`` is a target at rest
CLASSES = ("overtaken", "overtaking", "head_on", "crossing_give_way", "crossing_stand_on")
ENCOUNTERS = (*CLASSES, "static")
#: the classes whose target the own ship passes on its port side (turning to starboard) or
#: astern of: the modified obstacle starts with the logic that does so (docs/equations.md §9c)
GIVE_WAY = ("head_on", "crossing_give_way")


@dataclass(frozen=True)
class Sectors:
    """The classification thresholds [deg] (NTNU colav-simulator's evaluator's defaults)."""

    stern: tuple[float, float] = (112.5, 247.5)  #: the stern sector, relative bearing
    head_on: float = 13.0  #: both relative bearings within this of dead ahead


def relative_bearing(frm: tuple[float, float], heading: float,
                     to: tuple[float, float]) -> float:
    """The bearing of ``to`` from ``frm`` relative to ``heading``, clockwise, in degrees in
    ``[0, 360)``."""
    b = math.atan2(to[1] - frm[1], to[0] - frm[0]) - heading
    deg = math.degrees(b) % 360.0
    return 0.0 if deg >= 360.0 else deg


def classify(own: tuple[float, float], own_heading: float, own_speed: float,
             tgt: tuple[float, float], tgt_course: float, tgt_speed: float,
             sectors: Sectors = Sectors()) -> str:
    """The encounter class of a target (module docstring; docs/equations.md §9b)."""
    if tgt_speed == 0.0:
        return "static"
    beta = relative_bearing(own, own_heading, tgt)
    alpha = relative_bearing(tgt, tgt_course, own)
    lo, hi = sectors.stern
    if lo <= beta <= hi and tgt_speed > own_speed:
        return "overtaken"
    if lo <= alpha <= hi:
        return "overtaking"
    ho = sectors.head_on
    if (beta <= ho or beta >= 360.0 - ho) and (alpha <= ho or alpha >= 360.0 - ho):
        return "head_on"
    if 0.0 < beta < lo:
        return "crossing_give_way"
    if beta > hi:
        return "crossing_stand_on"
    if lo <= beta <= hi:
        # astern of us and not faster: it will not come up on us; the own ship stands on,
        # as for a target overtaking it
        return "overtaken"
    # dead ahead (beta = 0) but neither head-on nor overtaking: a target crossing our bow
    # line; the starboard convention of rule 15 (give way) is the cautious choice
    return "crossing_give_way"
