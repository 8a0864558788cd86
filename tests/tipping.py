"""An actuation that tips the twin from TC-6 over an edge at design parameters.

Found by a sweep of three-actuator actuations at the limits (156 / 256 mm) on the twin;
the tests check *why* it tips (the centre of mass crosses the edge), not only that it does.
"""
from __future__ import annotations

#: A1 to 256 mm, A4 and A6 to 156 mm [m].
TIPPING_TARGETS = {"A1": 0.256, "A4": 0.156, "A6": 0.156}
#: The open triangle across the TC-6 edge N7-N12.
TIPPED_FACE = "TO-11"
