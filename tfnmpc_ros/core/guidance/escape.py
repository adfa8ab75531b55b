"""The escape: when to leave the pitch band for the wider escape band, and when to come back.

Math names: dtheta_k the planned pitch offset from the held attitude (rad), k = 0 .. N-1; s_max the
largest predicted floor slack of a solve (m); b the pitch band (guidance.pitch_band_rad, 0: the
attitude held), b_e the escape band (guidance.escape_pitch_rad), s_e the trigger
(guidance.escape_slack_m), T_d the dwell (guidance.escape_dwell_s).

With the envelope model the guidance flies inside the band b: the mine-detection sensor faces the
ground. A solve in the band whose s_max exceeds s_e says that no command inside the band keeps h_min
within the preview: the airframe cannot follow the terrain ahead with its attitude held. Then, and
only then, the guidance trades attitude for safety:

  | state  | this tick's good solve                                          | next state | band |
  |--------|-----------------------------------------------------------------|------------|------|
  | BAND   | s_max > s_e                                                     | ESCAPE     | b_e  |
  | BAND   | otherwise                                                       | BAND       | b    |
  | ESCAPE | in escape >= T_d, s_max <= s_e and the preview is clear          | BAND       | b    |
  | ESCAPE | otherwise                                                       | ESCAPE     | b_e  |

A tick without a good solve (a failed or cut solve, no fresh state) changes nothing: the fallback
(fallback.py) decides what is flown, and the band stays as it is. The preview is clear when the
escape plan itself plans an offset beyond the band (by more than RETURN_TOL_RAD) only where the state
it leads to is more than RETURN_MARGIN_M above the floor's h_min: such an offset serves the tracking
(coming down after a climb the band could not fly), not the floor, and the band's slower way is safe
there. The dwell keeps a terrain edge from toggling the band every tick; should the band still not
keep h_min, its first solve says so and the escape starts again.

One object per guidance: the closed loop (core/mission/closed_loop.py) and the guidance node
(nodes/guidance.py through core/guidance/session.py) ask `band_rad` before each solve, tell `after`
the fallback's decision, and fly the good solves of an escape in the fallback's mode ESCAPE
(counted in the run metrics; ERROR on /diagnostics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import GuidanceParams
from .fallback import ESCAPE, NMPC

RETURN_TOL_RAD = math.radians(0.5)
RETURN_MARGIN_M = 5.0


@dataclass(frozen=True)
class Transition:
    entered: bool        # True: BAND -> ESCAPE; False: ESCAPE -> BAND
    why: str


class EscapeMonitor:
    """The escape state machine of the module doc (t in s)."""

    def __init__(self, guidance: GuidanceParams):
        self.enabled = bool(guidance.escape)
        self.band, self.wide = float(guidance.pitch_band_rad), float(guidance.escape_pitch_rad)
        self.trigger_m, self.dwell_s = float(guidance.escape_slack_m), float(guidance.escape_dwell_s)
        self.escaping = False
        self.since_s = -math.inf

    @property
    def band_rad(self) -> float:
        """The pitch band of the next solve."""
        return self.wide if self.escaping else self.band

    def leaves_band(self, sol) -> bool:
        """Whether this tick's solve `sol` (None: none) is flown as an escape: solved in the escape band,
        or planning offsets beyond the band where an escape plan opened it (ocp.py): the guidance is
        then leaving the held attitude, now or within its preview."""
        if self.escaping:
            return True
        dtheta = getattr(sol, "pitch_offset_rad", None)
        return dtheta is not None and float(np.max(np.abs(dtheta))) > self.band + RETURN_TOL_RAD

    def after(self, t_s: float, decision, sol) -> Transition | None:
        """After the fallback's `decision` (fallback.Decision) of the tick whose solution is `sol`: a good
        solve (flown in mode nmpc or escape) updates the state machine; any other tick changes nothing."""
        return self.update(t_s, sol if decision.mode in (NMPC, ESCAPE) else None)

    def update(self, t_s: float, sol) -> Transition | None:
        """After a tick whose good solve is `sol` (None: no good solve, nothing changes)."""
        if not self.enabled or sol is None:
            return None
        slack = float(getattr(sol, "floor_slack_max_m", 0.0))
        if not self.escaping:
            if slack > self.trigger_m:
                self.escaping, self.since_s = True, float(t_s)
                return Transition(True, f"no command inside the pitch band keeps h_min: predicted floor slack "
                                        f"{slack:.2f} m > guidance.escape_slack_m = {self.trigger_m} m")
            return None
        if t_s - self.since_s >= self.dwell_s - 1e-9 and slack <= self.trigger_m and self._clear(sol):
            self.escaping = False
            return Transition(False, f"preview clear: the escape plan leaves the band only more than "
                                     f"{RETURN_MARGIN_M:.0f} m above h_min (floor slack {slack:.2f} m)")
        return None

    def _clear(self, sol) -> bool:
        """The escape plan needs no offset beyond the band to keep h_min: wherever it plans one, the state
        it leads to is more than RETURN_MARGIN_M above the floor's h_min (so that offset serves the
        tracking, such as coming down after the climb, not the floor)."""
        dtheta = getattr(sol, "pitch_offset_rad", None)
        if dtheta is None:
            return True
        beyond = np.abs(np.asarray(dtheta, dtype=float)) > self.band + RETURN_TOL_RAD
        X, floor = np.asarray(sol.X, dtype=float), np.asarray(sol.h_min_along, dtype=float)
        margin = X[1:, 1] - floor[1:]  # dtheta_k flies the interval to x_{k+1}
        return not bool(np.any(beyond & (margin < RETURN_MARGIN_M)))
