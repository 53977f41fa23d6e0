"""The project's own nominals expressed through the plug-in protocol (docs/plugins.md):
``los`` and ``heading`` (the thesis' methods 1 and 2, docs/equations.md §3b) and ``colreg``
(docs/equations.md §10b).

``los`` and ``heading`` are evaluated at every step, so the virtual vessel computes them inline
(the thesis' arithmetic, bit for bit); the classes here are the same laws through the protocol,
for plug-ins to build on and for the test that compares the two (``tests/test_plugin.py``).
``colreg`` runs through the protocol in every case.
"""

from __future__ import annotations

import math

from guidance.colreg import ColregNominal, ColregTuning
from guidance.plugin import CaseParams, Command, Nominal, Situation


class LOS(Nominal):
    """Method 1 (docs/equations.md §3b): the LOS course back to the path at ``u_d``."""

    name = "los"
    period = 0.0

    def command(self, s: Situation) -> Command:
        return Command(s.path.los_course, s.u_d)


class Heading(Nominal):
    """Method 2 (docs/equations.md §3b): the path's own course at ``u_d``; the VS's rate law
    turns it into ``V1`` (the thesis' ``-N^T Z`` turns towards the same course)."""

    name = "heading"
    period = 0.0

    def command(self, s: Situation) -> Command:
        return Command(s.path.course, s.u_d)


class Colreg(Nominal):
    """The COLREG nominal (docs/equations.md §10b): of the candidate headings and speeds,
    the cheapest whose straight-line relative motion keeps every relevant circle (the one the
    barrier keeps the VS out of, ``keep_out``) clear over the horizon and passes head-on and
    give-way targets on the required side.  Re-decided every ``period`` seconds."""

    name = "colreg"
    period = ColregTuning.update

    def __init__(self, case: CaseParams) -> None:
        super().__init__(case)
        tuning = ColregTuning(range=case.colreg_range, horizon=case.colreg_horizon,
                              margin=case.colreg_margin, stand_on_range=case.stand_on_range)
        # the VS's largest speed rate: a slower candidate is reached only so fast (a plug-in
        # built from a case without it scores as if it were reached at once)
        self.chooser = ColregNominal(case.u_d, case.u_least, tuning,
                                     case.get("a_max", math.inf))

    def reset(self) -> None:
        c = self.chooser
        c.choice = None
        c.next_t = c.escort_until = -math.inf

    def command(self, s: Situation) -> Command:
        vs = s.vs
        circles = [(*o.keep_out, 0.0, 0.0, "static", math.hypot(vs.x - o.x, vs.y - o.y))
                   for o in s.static]
        circles += [(*t.keep_out, t.x_dot, t.y_dot, t.encounter,
                     math.hypot(vs.x - t.x, vs.y - t.y)) for t in s.targets]
        ships = [(o.x, o.y) for o in s.static] + [(t.x, t.y) for t in s.targets]
        Z = (math.cos(vs.course), math.sin(vs.course))
        psi, speed = self.chooser.choose(s.t, (vs.x, vs.y), vs.speed, Z, s.path.los_course,
                                         circles, velocity=(vs.x_dot, vs.y_dot), ships=ships)
        return Command(psi, speed)
