"""The ROS 2 node ``rig_sim``: a thin shell that puts a playout controller on the rig topics.

Topics and services (names relative, so ``--ros-args -r __ns:=/rig_a`` moves them together;
QoS from :mod:`rig_contract.qos`):

  rig/drive          (sub) rig_msgs/TimeHistory   drives to play (addressed by rig_name)
  rig/drive_chunks   (sub) rig_msgs/TimeHistoryChunk  a large drive in pieces (rig_contract.chunks)
  rig/playout_result (pub) rig_msgs/PlayoutResult  complete response, or why there is none
  rig/response_chunks (pub) rig_msgs/TimeHistoryChunk  a large response in pieces, published before
                                                   its PlayoutResult (whose response then has no
                                                   samples) when someone subscribes to them
  rig/force_stream   (pub) rig_msgs/ForceBlock     response blocks while playing
  rig/status         (pub) rig_msgs/RigStatus      state, channels, limits, model, instance id
                                                   (latched; every status_period_s and on every change)
  rig/playout_lease  (sub) rig_msgs/PlayoutLease   the requester of a drive still waits for it
                                                   (a drive whose lease lapses is ramped down)
  /diagnostics       (pub) diagnostic_msgs/DiagnosticArray (KeyValue "kernel": the backend)
  rig/reset          (srv) std_srvs/Trigger        clear an interlock trip (or a fault)
  rig/abort          (srv) std_srvs/Trigger        abort the playout in flight (ramp to zero)

The logic (state machine, validation, retry cache, interlocks, abort, pacing) is in
:mod:`rig_sim.playout`; messages <-> arrays go through :mod:`rig_contract.convert`.
"""
from __future__ import annotations

import sys
import threading
import uuid
from typing import Any, Optional, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time
from rig_contract import qos, rosargs
from rig_contract.chunks import Assembled, ChunkAssembler, ChunkError, chunk_messages, needs_chunks, publish_chunks
from rig_contract.codes import PURPOSE_NAMES, RESULT_CODES, STATE_CODES
from rig_contract.convert import channels_msg, samples_array, time_history_msg
from rig_msgs.msg import ForceBlock, PlayoutLease, PlayoutResult, RigStatus, TimeHistory, TimeHistoryChunk
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from .core.base import RigModel
from .core.registry import make_rig
from .node_params import (ParameterError, apply_limits, check_channels, declare_settings, default_rig_name,
                          optional_float, rig_kwargs)
from .playout import BlockEvent, DriveRequest, Outcome, PlayoutController, PlayoutWorker, RigState
from .stopping import stop_on_signals

ABORT_SERVICE: str = qos.ABORT_SERVICE
#: how long a stopping node waits for its last answer and status to be acknowledged, s
SHUTDOWN_ACK_S: float = 2.0

#: a large drive none of whose pieces arrived for this long is discarded, s
CHUNK_IDLE_S = 30.0


#: after its start the rig repeats its status this often, a few times (EARLY_STATUSES), whatever its
#: period: a client that matches the new status writer late gets the news of a restart (a new
#: instance id) from them at once rather than a whole status period later, s
EARLY_STATUS_S = 0.5
EARLY_STATUSES = 4


def stall_limit(status_period_s: float) -> float:
    """How long this process may stall before a drive in flight is stale, s: past three status periods
    (the client's dead verdict, at least 1 s) by a second."""
    return max(3.0 * float(status_period_s), 1.0) + 1.0

_LEVELS = {"idle": DiagnosticStatus.OK, "playing": DiagnosticStatus.OK, "tripped": DiagnosticStatus.ERROR,
           "fault": DiagnosticStatus.ERROR}


class RigSimNode(Node):
    """The emulated rig controller on the rig topics.

    Parameters
    ----------
    context : rclpy.context.Context, optional
        The context (tests give each their own).
    node_name : str
        The node's name.
    namespace : str
        The node's namespace (the default ``rig_name`` is it, without the leading slash).
    model : RigModel, optional
        A model to use instead of the ``rig`` parameter's.
    parameter_overrides : list of Parameter, optional
        Parameter values (as ``-p name:=value`` on the command line).
    """

    def __init__(self, *, context: Any = None, node_name: str = "rig_sim", namespace: Optional[str] = None,
                 model: Optional[RigModel] = None, parameter_overrides: Optional[Sequence[Parameter]] = None) -> None:
        super().__init__(node_name, context=context, namespace=namespace,
                         parameter_overrides=list(parameter_overrides or []))
        try:
            self.settings = declare_settings(self)
            self.model = self._make_model(model)
        except Exception:
            super().destroy_node()
            raise
        model = self.model
        self.rig_name = default_rig_name(self.get_namespace(), model.name, self.settings.rig_name)
        self.backend = model.backend
        self._status_lock = threading.Lock()
        self._stamp0 = self.get_clock().now()
        self.controller = PlayoutController(
            model, self.rig_name, block_size=self.settings.block_size,
            real_time_factor=self.settings.real_time_factor, abort_ramp_s=self.settings.abort_ramp_s,
            on_block=self._on_block, on_state=self._on_state, logger=self.get_logger(),
            stall_limit_s=stall_limit(self.settings.status_period_s))
        self.instance_id = uuid.uuid4().hex          # new at every start: a client sees a restart
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.pub_result = self.create_publisher(PlayoutResult, qos.RESULT_TOPIC, qos.RESULTS)
        self.pub_stream = self.create_publisher(ForceBlock, qos.STREAM_TOPIC, qos.STREAM)
        self.pub_status = self.create_publisher(RigStatus, qos.STATUS_TOPIC, qos.LATCHED)
        self.pub_diag = self.create_publisher(DiagnosticArray, qos.DIAGNOSTICS_TOPIC, qos.RELIABLE)
        self.worker = PlayoutWorker(self.controller, self._publish_outcome)
        self.sub_drive = self.create_subscription(TimeHistory, qos.DRIVE_TOPIC, self._on_drive, qos.RELIABLE)
        self.sub_lease = self.create_subscription(PlayoutLease, qos.LEASE_TOPIC, self._on_lease, qos.RELIABLE)
        self.assembler = ChunkAssembler()
        self.sub_chunks = self.create_subscription(TimeHistoryChunk, qos.DRIVE_CHUNKS_TOPIC, self._on_drive_chunk,
                                                   qos.CHUNKS)
        self.pub_chunks = self.create_publisher(TimeHistoryChunk, qos.RESPONSE_CHUNKS_TOPIC, qos.CHUNKS)
        self.chunk_timer = self.create_timer(CHUNK_IDLE_S / 3, self._expire_chunks)
        self.srv_reset = self.create_service(Trigger, qos.RESET_SERVICE, self._on_reset)
        self.srv_abort = self.create_service(Trigger, ABORT_SERVICE, self._on_abort)
        self.timer = self.create_timer(self.settings.status_period_s, self._publish_status)
        self._early = 0
        self.early_timer = self.create_timer(EARLY_STATUS_S, self._early_status)
        self._publish_status()
        self.get_logger().info(
            f"rig {self.rig_name!r} ready: model {model.name!r}, kernel {self.backend}; drives "
            f"{model.drive_channels}, responses {model.response_channels} at {model.sample_rate:g} Hz; "
            f"real_time_factor {self.settings.real_time_factor:g}; instance {self.instance_id}")

    def _make_model(self, model: Optional[RigModel]) -> RigModel:
        """The ``rig`` parameter's model (unless one is given), with the limit parameters applied."""
        if model is None:
            try:
                model = make_rig(self.settings.rig, **rig_kwargs(self.settings))
            except ValueError as exc:
                raise ParameterError("rig", str(exc)) from None
            check_channels(model, self.settings)
        apply_limits(model, self.settings)
        return model

    # -- status ---------------------------------------------------------------------------
    def _header(self, stamp: Optional[Time] = None) -> Header:
        return Header(stamp=(stamp or self.get_clock().now()).to_msg(), frame_id=self.rig_name)

    def status_msg(self, st: Optional[RigState] = None) -> RigStatus:
        """The rig's status as a message.

        Parameters
        ----------
        st : RigState, optional
            The state (default: the controller's now).

        Returns
        -------
        RigStatus
            Channels, units, limits, sample rate, rig_name and the state.
        """
        st = st or self.controller.snapshot()
        m = self.model
        return RigStatus(header=self._header(), rig_name=self.rig_name, state=STATE_CODES[st.state],
                         reason=st.reason, channel=st.channel, drive_id=st.drive_id, progress=float(st.progress),
                         sample_rate=float(m.sample_rate), drive_channels=m.drive_channels,
                         drive_units=m.drive_units, response_channels=m.response_channels,
                         response_units=m.response_units, drive_limits=[float(v) for v in m.drive_limits],
                         response_limits=[float(v) for v in m.response_limits],
                         playouts_completed=int(st.playouts_completed),
                         status_period=float(self.settings.status_period_s), kernel=str(self.backend),
                         model=str(m.name), instance_id=self.instance_id)

    def _publish_status(self, st: Optional[RigState] = None) -> None:
        with self._status_lock:
            st = st or self.controller.snapshot()
            status = self.status_msg(st)
            self.pub_status.publish(status)
            diag = DiagnosticStatus(
                level=_LEVELS[st.state], name=f"{self.get_name()}: rig", hardware_id=self.rig_name,
                message=st.state + (f": {status.reason}" if status.reason else ""),
                values=[KeyValue(key="kernel", value=self.backend), KeyValue(key="model", value=self.model.name),
                        KeyValue(key="drive_id", value=status.drive_id),
                        KeyValue(key="progress", value=f"{status.progress:.3f}"),
                        KeyValue(key="trip_channel", value=status.channel),
                        KeyValue(key="playouts_completed", value=str(status.playouts_completed)),
                        KeyValue(key="sample_rate", value=f"{status.sample_rate:g}")])
            self.pub_diag.publish(DiagnosticArray(header=status.header, status=[diag]))

    def _early_status(self) -> None:
        self._publish_status()
        self._early += 1
        if self._early >= EARLY_STATUSES:
            self.early_timer.cancel()

    def _on_state(self, st: RigState) -> None:
        self._publish_status(st)

    # -- services and parameters ----------------------------------------------------------
    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.controller.reset()
        return response

    def _on_abort(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.controller.abort("aborted on request (rig/abort)")
        if response.success:
            self.get_logger().warning(response.message)
        return response

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name == "real_time_factor":
                value = optional_float(p.value)
                if value is None or value < 0:
                    return SetParametersResult(successful=False, reason="real_time_factor: a number >= 0")
                self.controller.real_time_factor = value
        return SetParametersResult(successful=True)

    # -- drives and answers ---------------------------------------------------------------
    def _on_drive(self, msg: TimeHistory) -> None:
        req = DriveRequest(drive_id=msg.id, rig_name=msg.rig_name, sample_rate=float(msg.sample_rate),
                           channels=[c.name for c in msg.channels], units=[c.unit for c in msg.channels],
                           samples=[samples_array(c.samples) for c in msg.channels], purpose=int(msg.purpose),
                           iteration=int(msg.iteration), deadline_s=float(msg.deadline_s),
                           lease_s=float(msg.lease_s), received=self.controller.receipt_time())
        self._queue(req)

    def _on_lease(self, msg: PlayoutLease) -> None:
        if msg.rig_name == self.rig_name:
            self.controller.renew(str(msg.drive_id), float(msg.elapsed_s))

    def _on_drive_chunk(self, msg: TimeHistoryChunk) -> None:
        """A piece of a large drive; the drive is queued like :meth:`_on_drive`'s once complete."""
        try:
            whole = self.assembler.add(msg)
        except ChunkError as exc:
            self._answer_bad_pieces(msg, str(exc))
            return
        for rid in self.assembler.dropped:
            self.get_logger().warning(f"drive {rid!r}: discarded incomplete (a newer large drive arrived)")
        self.assembler.dropped.clear()
        if whole is not None:
            self._queue(drive_request(whole, self.controller.receipt_time()))

    def _answer_bad_pieces(self, msg: TimeHistoryChunk, why: str) -> None:
        """A drive whose pieces contradict each other: answered REJECTED (if it is this rig's)."""
        if msg.part.rig_name != self.rig_name:
            return
        self.get_logger().warning(f"drive {msg.part.id!r} rejected: {why}")
        self.pub_result.publish(PlayoutResult(header=self._header(), drive_id=msg.part.id,
                                              result=RESULT_CODES["rejected"], reason=why))

    def _expire_chunks(self) -> None:
        for rid in self.assembler.stale(CHUNK_IDLE_S):
            self.get_logger().warning(f"drive {rid!r}: {self.assembler.describe_missing(rid)} for "
                                      f"{CHUNK_IDLE_S:g} s; discarded (the sender retries)")
            self.assembler.discard(rid)

    def _queue(self, req: DriveRequest) -> None:
        if self.controller.addressed(req):      # another rig's drive is not even queued
            self.get_logger().debug(f"drive {req.drive_id!r} received: {len(req.samples)} channels x "
                                    f"{len(req.samples[0]) if req.samples else 0} samples")
            self.worker.submit(req)

    def _on_block(self, ev: BlockEvent) -> None:
        m = self.model
        if ev.first_sample == 0:
            self._stamp0 = self.get_clock().now()
        stamp = self._stamp0 + Duration(nanoseconds=int(ev.first_sample / m.sample_rate * 1e9))
        self.pub_stream.publish(ForceBlock(
            header=self._header(stamp), drive_id=ev.drive_id, first_sample=int(ev.first_sample),
            total_samples=int(ev.total_samples), sample_rate=float(m.sample_rate),
            channels=channels_msg(m.response_channels, m.response_units, ev.response)))

    def result_msg(self, outcome: Outcome, with_samples: bool = True) -> PlayoutResult:
        """An outcome as a PlayoutResult whose response carries the drive's id and this rig's name.

        Parameters
        ----------
        outcome : Outcome
            The controller's answer.
        with_samples : bool
            False: the response's channels without samples (they went as pieces).

        Returns
        -------
        PlayoutResult
            The message.
        """
        m, req = self.model, outcome.request
        header = self._header()
        samples = outcome.response.reshape(-1, len(m.responses))
        response = time_history_msg(samples if with_samples else samples[:0], sample_rate=m.sample_rate,
                                    names=m.response_channels, units=m.response_units, kind="response",
                                    purpose=PURPOSE_NAMES.get(req.purpose, ""), iteration=req.iteration,
                                    record_id=req.drive_id, rig_name=self.rig_name, header=header)
        response.purpose = int(req.purpose)
        return PlayoutResult(header=header, drive_id=req.drive_id, result=RESULT_CODES[outcome.result],
                             reason=outcome.reason, channel=outcome.channel,
                             samples_played=int(outcome.samples_played), response=response)

    def _publish_outcome(self, outcome: Outcome) -> None:
        """The answer: one PlayoutResult, or a large response's pieces first and then the result
        without samples, when someone listens to the pieces (rig_contract.chunks)."""
        response = outcome.response.reshape(-1, len(self.model.responses))
        self.get_logger().debug(f"result of {outcome.request.drive_id!r} publishing: {outcome.result}, "
                                f"{response.nbytes / 1e6:.1f} MB")
        if not (needs_chunks(response) and self.pub_chunks.get_subscription_count() > 0):
            self.pub_result.publish(self.result_msg(outcome))
            return
        m, req = self.model, outcome.request
        count, acked = publish_chunks(self.pub_chunks, chunk_messages(
            response, sample_rate=m.sample_rate, names=m.response_channels, units=m.response_units,
            kind="response", purpose=int(req.purpose), iteration=req.iteration, record_id=req.drive_id,
            rig_name=self.rig_name, header=self._header()))
        if not acked:
            self.get_logger().warning(f"response of {req.drive_id!r}: {count} pieces sent, not all acknowledged")
        self.pub_result.publish(self.result_msg(outcome, with_samples=False))

    def destroy_node(self) -> None:
        """Abort the playout in flight (answered ABORTED), stop the worker, and destroy the node
        once the answer is acknowledged by the matched readers (at most ``SHUTDOWN_ACK_S``): a
        destroyed writer would otherwise take an unacknowledged answer with it."""
        self.worker.close()
        for pub in (self.pub_result, self.pub_status):
            if pub.get_subscription_count() > 0:
                pub.wait_for_all_acked(Duration(seconds=SHUTDOWN_ACK_S))
        super().destroy_node()


def drive_request(whole: Assembled, received: float = 0.0) -> DriveRequest:
    """A drive reassembled from its pieces as the controller's request.

    Parameters
    ----------
    whole : Assembled
        The reassembled drive.
    received : float
        When it was complete (time.monotonic(); 0: when it is handled).

    Returns
    -------
    DriveRequest
        Its channels as columns of the one reassembled array.
    """
    return DriveRequest(drive_id=whole.record_id, rig_name=whole.rig_name, sample_rate=whole.sample_rate,
                        channels=whole.names, units=whole.units,
                        samples=[whole.data[:, i] for i in range(whole.data.shape[1])],
                        purpose=int(whole.purpose), iteration=int(whole.iteration),
                        deadline_s=float(whole.deadline_s), lease_s=float(whole.lease_s), received=received)


def command_line_problem(argv: list[str]) -> Optional[str]:
    """The one line refusing a malformed ROS argument or params file (or one without a block for
    this node), or None; a params file's blocks for other nodes are warned about on stderr.

    Parameters
    ----------
    argv : list of str
        The command line, program name first.

    Returns
    -------
    str or None
        What is wrong, one line.
    """
    _, ros = rosargs.split_args(argv[1:])
    try:
        files = rosargs.check_ros_args(ros)
        ns, name = rosargs.node_name_of(ros, "rig_sim")
        for warning in rosargs.params_file_blocks(files, ns, name):
            sys.stderr.write(f"rig_sim: warning: {warning}\n")
    except rosargs.ArgumentError as exc:
        return str(exc)
    return None


def run(args: Optional[list[str]], stop: threading.Event) -> int:
    """Run the node until ``stop`` is set (by SIGINT or SIGTERM, see :mod:`rig_sim.cli`).

    Parameters
    ----------
    args : list of str, optional
        Command line (default ``sys.argv``), with ``--ros-args``.
    stop : threading.Event
        Set to stop: the playout in flight is aborted (and answered), the node destroyed.

    Returns
    -------
    int
        0 after a clean stop; 2 after a bad parameter (one line ``rig_sim: error: parameter
        <name>: <reason>`` on stderr).
    """
    argv = list(sys.argv if args is None else args)
    problem = command_line_problem(argv)
    if problem is None:
        problem = rosargs.init(argv, signal_handler_options=SignalHandlerOptions.NO)
        problem = problem and f"ROS arguments: {problem}"
    if problem:
        sys.stderr.write(f"rig_sim: error: {problem}\n")
        return 2
    node: Optional[RigSimNode] = None
    executor = SingleThreadedExecutor()
    try:
        try:
            node = RigSimNode()
        except ParameterError as exc:
            sys.stderr.write(f"rig_sim: error: {exc}\n")
            return 2
        executor.add_node(node)
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()
    return 0


def main(args: Optional[list[str]] = None) -> int:
    """Take SIGINT and SIGTERM, then :func:`run` (the executable enters at :func:`rig_sim.cli.main`).

    Parameters
    ----------
    args : list of str, optional
        Command line.

    Returns
    -------
    int
        The exit status of :func:`run`.
    """
    return run(args, stop_on_signals())


if __name__ == "__main__":
    raise SystemExit(main())
