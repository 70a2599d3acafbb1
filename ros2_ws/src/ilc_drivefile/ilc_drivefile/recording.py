"""Wiring of a run's record for ``iterate``: the MCAP writer, the progress line, their ROS feeds.

The record itself is ROS-graph-free (:mod:`ilc_drivefile.record.writer`); here it is fed from the
node: the rig's status (subscription), every drive as published with the rig's answer (the
rig client's ``on_result`` hook) and, for the progress line, the streamed force blocks.
"""
from __future__ import annotations

from typing import Any, Optional, TextIO

from rig_contract.qos import LATCHED, STATUS_TOPIC, STREAM, STREAM_TOPIC
from rig_msgs.msg import ForceBlock, RigStatus

from .core.campaign import CampaignResult, Observer
from .core.records import TimeHistory
from .record.writer import CampaignRecorder
from .node import IlcNode
from .parameters import IterateSettings
from .progress import ConsoleProgress
from .ros_rig import RigInfo
from .rundir import MCAP, RunDirectory


class CampaignRecording:
    """The MCAP record and the progress line of one run, subscribed to the rig's topics."""

    def __init__(self, node: IlcNode, run: RunDirectory, target: TimeHistory, info: RigInfo, *,
                 out: TextIO, settings: Optional[IterateSettings] = None, campaign_id: str = "",
                 progress: bool = True, target_name: str = "") -> None:
        """``settings``/``campaign_id``: the campaign's (a resumed one keeps its own); an existing
        record in ``run`` is continued."""
        self.node = node
        s = settings or node.settings
        self.logger = CampaignRecorder(
            run.file(MCAP), campaign_id=campaign_id or node.campaign_id, channel_names=list(target.channel_names),
            units=list(target.units), drive_channels=list(info.drive_channels), drive_units=list(info.drive_units),
            sample_rate=info.sample_rate, target=target.data, parameters=dict(s.values),
            method=s.config.method, tolerance_pct=s.config.tolerance_pct, rig_name=info.name, target_name=target_name)
        if MCAP not in run.outputs:
            run.outputs.append(MCAP)
        self._previous = node.rig.on_result
        node.rig.on_result = self._on_result
        self.subs = [node.create_subscription(RigStatus, node.rig.topic(STATUS_TOPIC), self.logger.log_rig_status,
                                              LATCHED)]
        self.progress: Optional[ConsoleProgress] = None
        if progress:
            self.progress = ConsoleProgress(out=out)
            self.subs.append(node.create_subscription(ForceBlock, node.rig.topic(STREAM_TOPIC),
                                                      self.progress.on_force_block, STREAM))
        self._closed: Optional[dict[str, Any]] = None

    @property
    def observers(self) -> list[Observer]:
        """The progress line first (it clears itself before the per-iteration lines print), then the record."""
        return [o for o in (self.progress, self.logger) if o is not None]

    def _on_result(self, drive_msg, result_msg) -> None:
        if self._previous is not None:
            self._previous(drive_msg, result_msg)
        try:
            self.logger.log_playout_result(drive_msg, result_msg)
        except Exception as exc:  # the record must never stop the campaign
            self.node.get_logger().error(f"campaign record: {exc}")

    def drain(self) -> None:
        """Wait until the record holds everything recorded so far (before a checkpoint)."""
        self.logger.drain(timeout=600.0)

    def close(self, result: Optional[CampaignResult]) -> dict[str, Any]:
        """Unsubscribe, clear the progress line, close the MCAP; returns its summary (idempotent)."""
        if self._closed is not None:
            return self._closed
        self.node.rig.on_result = self._previous
        for sub in self.subs:
            self.node.destroy_subscription(sub)
        if self.progress is not None:
            self.progress.close()
        self._closed = self.logger.close(result)
        return self._closed
