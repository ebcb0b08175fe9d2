"""What every susie_bench env shares about its physics: the error it raises when the simulation
blows up, and the check that notices it.

MuJoCo checks for non-finite positions, velocities and accelerations itself and, on finding
one, *resets the data and carries on* with only a warning counter to show for it; a rising
counter is therefore the blow-up signal.
"""

from __future__ import annotations

import mujoco

INSTABILITY_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC,
)


class PhysicsError(RuntimeError):
    """The simulation became unstable (non-finite state or MuJoCo's bad-acceleration warning)."""


def instability_count(data: mujoco.MjData) -> int:
    """How many times MuJoCo has found the simulation unstable (and silently reset it)."""
    return sum(data.warning[w].number for w in INSTABILITY_WARNINGS)


def instability_stats(data: mujoco.MjData) -> list:
    """The warning counters :func:`instability_count` adds up, as live views of ``data`` (read
    ``.number``; cheaper than indexing ``data.warning`` every step)."""
    return [data.warning[w] for w in INSTABILITY_WARNINGS]
