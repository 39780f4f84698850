"""The recorded run that every recording simulator returns (the engine's simulate_recorded,
the reference stepper)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from neolane.arrivals import Arrivals

if TYPE_CHECKING:
    from neolane.detectors import Detectors


@dataclass(frozen=True)
class Recording:
    """A recorded run. fcd: dict of columns FCD_COLUMNS (time [s], id, lane, pos [m],
    speed [m/s], accel [m/s2], class, route); lane_changes: dict of LC_COLUMNS (time [s],
    id, from, to, pos [m], reason code); metrics: raw accumulators [N_METRICS];
    detectors: the detector setup recorded (None: none); det: its accumulators
    [interval, detector, lane, layout.DET_*] (``neolane.detectors.table`` reads them)."""

    fcd: dict
    lane_changes: dict
    metrics: np.ndarray
    arrivals: Arrivals
    detectors: "Detectors | None" = None
    det: np.ndarray | None = None
