"""A rig model in the test's own process standing in for iterate's ROS rig client (no DDS)."""
from __future__ import annotations

from typing import Optional

import numpy as np


class ModelRig:
    """The node's rig client replaced by a rig_sim model (``make_rig(model, **kwargs)``) played in
    this process: what iterate does with a rig is seen without DDS. Its ``nan_at``-th playout
    returns NaN in one sample (a transducer gone bad); ``played`` lists every playout's purpose."""

    def __init__(self, model: str = "suspension", *, name: Optional[str] = None, nan_at: Optional[int] = None,
                 **kwargs) -> None:
        from ilc_drivefile.ros_rig import RigInfo
        from rig_sim.core.registry import make_rig
        self.model = m = make_rig(model, **kwargs)
        self.name = name or f"inprocess-{model}"
        self.info = RigInfo(name=self.name, sample_rate=m.sample_rate, drive_channels=m.drive_channels,
                            drive_units=m.drive_units, response_channels=m.response_channels,
                            response_units=m.response_units, drive_limits=np.asarray(m.drive_limits),
                            response_limits=np.asarray(m.response_limits), model=model)
        self.sample_rate, self.drive_channels, self.drive_limits = m.sample_rate, m.drive_channels, m.drive_limits
        self.response_channels, self.response_limits = m.response_channels, m.response_limits
        self.last_drive_id, self.on_result, self.status, self.drive_label = "", None, None, ""
        self.nan_at = nan_at
        self.played: list[str] = []

    def wait_for_rig(self, timeout_s):
        return self.info

    def topic(self, relative):
        return f"/{self.name.replace('-', '_')}/{relative}"       # a topic name has no '-'


    def play(self, drive, purpose="", iteration=-1):
        self.played.append(purpose)
        y = self.model.play(drive)
        if len(self.played) == self.nan_at:
            y[len(y) // 2, 2] = np.nan
        return y
