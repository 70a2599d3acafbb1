"""The ``rig_msgs/IterationReport`` builder: one iteration of a campaign as a message."""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from rig_msgs.msg import IterationReport
from std_msgs.msg import Header

#: the playout purposes an IterationReport counts, in its field order
REPORT_PURPOSES = ("identification", "initial", "estimating", "iteration", "rejected")


def playouts_total(playouts: Mapping[str, int]) -> int:
    """Every playout except identification (the count the method comparison uses)."""
    return int(sum(int(v) for k, v in playouts.items() if k != "identification"))


def iteration_report_msg(*, header: Header, campaign_id: str, method: str, iteration: int, drive_id: str,
                         channel_names: Sequence[str], rms_error_pct: Sequence[float], gain: float,
                         tolerance_pct: float, accepted: bool, converged: bool,
                         playouts: Mapping[str, int]) -> IterationReport:
    """An IterationReport; ``playouts`` maps purpose -> count so far (missing purposes are 0)."""
    errors = [float(v) for v in rms_error_pct]
    counts = {p: int(playouts.get(p, 0)) for p in REPORT_PURPOSES}
    return IterationReport(
        header=header, campaign_id=str(campaign_id), method=str(method), iteration=int(iteration),
        drive_id=str(drive_id), channel_names=[str(c) for c in channel_names], rms_error_pct=errors,
        max_rms_error_pct=float(np.max(errors)) if errors else float("nan"), gain=float(gain),
        tolerance_pct=float(tolerance_pct), accepted=bool(accepted), converged=bool(converged),
        playouts_identification=counts["identification"], playouts_initial=counts["initial"],
        playouts_estimating=counts["estimating"], playouts_iteration=counts["iteration"],
        playouts_rejected=counts["rejected"], playouts_total=playouts_total(playouts))
