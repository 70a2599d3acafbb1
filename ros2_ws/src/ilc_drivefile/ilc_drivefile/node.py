"""The ILC node: its parameters, the rig client, and the target and iteration-report topics.

The campaign itself runs in the ROS-free core (:mod:`ilc_drivefile.core.campaign`) on the
caller's thread while an executor spins this node elsewhere; :mod:`ilc_drivefile.iterate`
composes the two.
"""
from __future__ import annotations

from typing import Any, Optional

import numpy as np
from rclpy.node import Node
from rig_contract.convert import time_history_msg
from rig_contract.qos import LATCHED, RELIABLE, REPORT_TOPIC, TARGET_TOPIC
from rig_contract.reports import iteration_report_msg
from rig_msgs.msg import IterationReport, TimeHistory
from std_msgs.msg import Header

from .core.campaign import IterationRecord, Observer
from .parameters import PARAMETERS, IterateSettings, ParameterError, descriptor, settings_from_values
from .ros_rig import RosRig
from .runlog import EchoLogger


class IlcNode(Node):
    """Owns the ROS endpoints of a campaign; see :mod:`ilc_drivefile.iterate` for the flow.

    Raises :class:`~ilc_drivefile.parameters.ParameterError` for a bad parameter value.
    """

    def __init__(self, *, context=None, node_name: str = "ilc_drivefile", parameter_overrides=None,
                 on_result=None, stop=None, echo_log: bool = False) -> None:
        """``echo_log``: rcl's console output is off (the executable's ``--disable-stdout-logs``);
        the node's logger echoes on stderr itself (:mod:`.runlog`)."""
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides or [])
        self._run_logger = EchoLogger(super().get_logger(), echo=echo_log)
        for p in PARAMETERS:
            # dynamic typing: an integer given for a float is converted, not refused by rclpy
            self.declare_parameter(p.name, p.default, descriptor(p))
        refuse_unknown(self)
        self.settings: IterateSettings = settings_from_values(
            {p.name: self.get_parameter(p.name).value for p in PARAMETERS})
        s = self.settings
        self.rig = RosRig(self, namespace=s.rig_namespace, rig_name=s.rig_name,
                          response_timeout_s=s.response_timeout_s, on_result=on_result, stop=stop)
        self.pub_target = self.create_publisher(TimeHistory, TARGET_TOPIC, LATCHED)
        self.pub_report = self.create_publisher(IterationReport, REPORT_TOPIC, RELIABLE)
        self.campaign_id = self.rig.campaign_tag

    def get_logger(self) -> EchoLogger:   # type: ignore[override]
        """The node's logger (:class:`~ilc_drivefile.runlog.EchoLogger`: rcl, and the console echo)."""
        logger = getattr(self, "_run_logger", None)
        return logger if logger is not None else EchoLogger(super().get_logger(), echo=False)

    def stamp(self) -> Header:
        return Header(stamp=self.get_clock().now().to_msg())

    def publish_target(self, data: np.ndarray, sample_rate: float, names: list[str], units: list[str]) -> None:
        self.pub_target.publish(time_history_msg(
            data, sample_rate=sample_rate, names=names, units=units, kind="target", purpose="target",
            record_id=f"{self.campaign_id}-target", header=self.stamp()))

    def report_msg(self, record: IterationRecord, converged: bool, channel_names: list[str]) -> IterationReport:
        cfg = self.settings.config
        return iteration_report_msg(
            header=self.stamp(), campaign_id=self.campaign_id, method=cfg.method, iteration=record.iteration,
            drive_id=self.rig.last_drive_id, channel_names=channel_names, rms_error_pct=record.rms_error_pct,
            gain=record.gain, tolerance_pct=cfg.tolerance_pct, accepted=record.accepted, converged=converged,
            playouts=record.playouts)


class ReportPublisher(Observer):
    """Publishes an IterationReport per iteration (for live plots and loggers)."""

    def __init__(self, node: IlcNode, channel_names: list[str]) -> None:
        self.node = node
        self.channel_names = channel_names
        self.last: Optional[IterationReport] = None

    def iteration_done(self, record: IterationRecord, converged: bool) -> None:
        self.last = self.node.report_msg(record, converged, self.channel_names)
        self.node.pub_report.publish(self.last)


def refuse_unknown(node: Node) -> None:
    """ParameterError for a value given (``-p``, a params file's block for this node, overrides)
    to a parameter the node does not declare, naming the closest one."""
    from rig_contract.rosargs import unknown_overrides
    unknown = unknown_overrides(node, [p.name for p in PARAMETERS])
    if unknown:
        name, near = unknown[0]
        raise ParameterError(name, "unknown parameter of iterate" + (f" (did you mean {near}?)" if near else "")
                             + "; 'iterate --help' lists them")


def parameter_values(node: Node) -> dict[str, Any]:
    """The node's iterate parameters as ``{name: value}``."""
    return {p.name: node.get_parameter(p.name).value for p in PARAMETERS}
