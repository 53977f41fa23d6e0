"""A nominal that only follows the path and never avoids anything (docs/plugins.md).

Run it unfiltered and it collides; under the project's barrier the safety filter keeps it
clear::

    shipcosim run CASES.csv --plugin examples/plugins/straight.py --out out

with ``nominal = straight`` in the cases' ``nominal`` column.
"""

from guidance.plugin import Command, Nominal, Situation


class Straight(Nominal):
    """The path's own course at the desired speed, whatever is ahead."""

    name = "straight"
    period = 1.0

    def command(self, s: Situation) -> Command:
        return Command(course=s.path.course, speed=s.u_d)
