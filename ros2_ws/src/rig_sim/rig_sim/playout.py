"""The rig controller's playout logic without ROS: states, validation, cache, trips, abort.

State machine, drive validation, retry cache, interlocks, abort and real-time pacing.

:class:`PlayoutController` owns a :class:`rig_sim.core.base.RigModel` and answers
:class:`DriveRequest` s with :class:`Outcome` s:

* a drive addressed to another rig (``rig_name``, including empty) is ignored: not played,
  not answered (one warning per drive id), so two rigs on one domain never both play it;
* a retried drive id that was already played is answered from the cache, not played twice;
* a drive is validated (channels by name, units, sample rate, equal non-zero lengths, finite)
  and rejected with a one-line reason;
* an interlock (drive or response limit, actuator stroke) trips the rig: TRIPPED with the
  channel and reason; drives are rejected until :meth:`PlayoutController.reset`;
* :meth:`PlayoutController.abort` stops the playout in flight: the drive ramps to zero over a
  short cosine (simulated, so the specimen is unloaded gently) and the answer is ABORTED
  with the samples played;
* a stale drive (:mod:`.staleness`: past its deadline, its requester's lease lapsed or revoked,
  or this process stalled) is not started (REJECTED) and not finished: it ramps down like an
  abort (ABORTED, the reason saying why).

The playout is simulated in blocks of ``block_size`` samples; between blocks the abort flag
is checked, and with ``real_time_factor`` > 0 each block is released (``on_block``) when its
last sample is due in real time.  :class:`PlayoutWorker` runs the controller on a thread.
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from collections import OrderedDict
from dataclasses import replace
from typing import Any, Callable, Optional

import numpy as np

from .core.base import InterlockTrip, Playout, RigModel
from .drives import BlockEvent, DriveRequest, Outcome, RigState, validate_drive
from .staleness import LeaseBook, StallWatch, stale_reason

__all__ = ["IDLE", "PLAYING", "TRIPPED", "FAULT", "COMPLETED", "REJECTED", "ABORTED", "DriveRequest",
           "Outcome", "RigState", "BlockEvent", "PlayoutController", "PlayoutWorker", "validate_drive"]

# states (rig_contract.codes.STATE_CODES names)
IDLE, PLAYING, TRIPPED, FAULT = "idle", "playing", "tripped", "fault"
# results (rig_contract.codes.RESULT_CODES names; "tripped" is both)
COMPLETED, REJECTED, ABORTED = "completed", "rejected", "aborted"
#: samples the retry cache keeps at most, bytes (the latest outcome is always kept)
CACHE_BYTES = 512 * 1024 * 1024


class PlayoutController:
    """The rig controller's state machine (idle, playing, tripped, fault) around a model.

    Parameters
    ----------
    model : RigModel
        The rig model.
    rig_name : str
        The name drives must be addressed to.
    block_size : int
        Samples simulated (and streamed) per block.
    real_time_factor : float
        0 = as fast as possible; r > 0 = each block is released when due at r x real time.
    abort_ramp_s : float
        Length of the ramp to zero after an abort, s.
    cache_size : int
        Played outcomes kept for retried ids.
    cache_bytes : int
        Their response and drive samples kept at most (the latest outcome always: a 24-channel
        30-minute playout is 354 MB, eight of them would be 2.8 GB).
    on_block : callable, optional
        Called with a :class:`BlockEvent` for every block (on the playing thread).
    on_state : callable, optional
        Called with a :class:`RigState` on every state change.
    logger : object, optional
        Has ``info``, ``warning`` and ``error`` (an rclpy or a :mod:`logging` logger).
    stall_limit_s : float
        A stall of this process longer than this makes the drive in flight stale (0: not watched).
    """

    def __init__(self, model: RigModel, rig_name: str, *, block_size: int = 128, real_time_factor: float = 0.0,
                 abort_ramp_s: float = 0.25, cache_size: int = 8, cache_bytes: int = CACHE_BYTES,
                 on_block: Optional[Callable[[BlockEvent], None]] = None,
                 on_state: Optional[Callable[[RigState], None]] = None, logger: Any = None,
                 stall_limit_s: float = 0.0) -> None:
        if block_size < 1 or real_time_factor < 0 or abort_ramp_s < 0 or cache_size < 0:
            raise ValueError("block_size >= 1, real_time_factor >= 0, abort_ramp_s >= 0 and cache_size >= 0")
        self.model = model
        self.rig_name = str(rig_name)
        self.block_size = int(block_size)
        self.real_time_factor = float(real_time_factor)
        self.abort_ramp_samples = max(2, int(round(abort_ramp_s * model.sample_rate)))
        self.on_block, self.on_state = on_block, on_state
        self.log = logger if logger is not None else logging.getLogger("rig_sim")
        self._lock = threading.Lock()
        self._state = RigState(IDLE, "", "", "", 0.0, 0)
        self._cache: "OrderedDict[str, Outcome]" = OrderedDict()
        self._cache_size = int(cache_size)
        self._cache_bytes = int(cache_bytes)
        self._ignored: "OrderedDict[str, None]" = OrderedDict()
        self._abort = threading.Event()
        self._abort_reason = ""
        self._hurry = threading.Event()
        self._current: Optional[Playout] = None
        self.leases = LeaseBook()
        self.watch: Optional[StallWatch] = StallWatch(stall_limit_s) if stall_limit_s > 0 else None

    # -- state ---------------------------------------------------------------------------
    def snapshot(self) -> RigState:
        """The current state (thread-safe).

        Returns
        -------
        RigState
            State, reason, channel, drive id, progress, playouts completed.
        """
        with self._lock:
            return self._state

    def _set(self, notify: bool = True, **changes: Any) -> None:
        with self._lock:
            self._state = replace(self._state, **changes)
            state = self._state
        if notify and self.on_state is not None:
            self.on_state(state)

    def reset(self) -> tuple[bool, str]:
        """Clear a trip or a fault.

        Returns
        -------
        success : bool
            False while playing.
        message : str
            What happened.
        """
        state = self.snapshot().state
        if state == PLAYING:
            return False, "rig is playing; a reset clears trips and faults only"
        self._set(state=IDLE, reason="", channel="")
        if state == IDLE:
            return True, "rig was not tripped"
        self.log.info(f"{state} cleared by reset")
        return True, "trip cleared" if state == TRIPPED else "fault cleared"

    def abort(self, reason: str = "aborted on request") -> tuple[bool, str]:
        """Abort the playout in flight: its drive ramps to zero, the answer is ABORTED.

        Parameters
        ----------
        reason : str
            The start of the answer's reason.

        Returns
        -------
        success : bool
            False when nothing is playing or an abort is already under way.
        message : str
            What happens.
        """
        with self._lock:
            playout, state = self._current, self._state
            if state.state != PLAYING or playout is None:
                return False, f"nothing to abort: the rig is {state.state}"
            if self._abort.is_set():
                return False, f"drive {state.drive_id!r} is already being aborted"
            self._abort_reason = reason
            self._abort.set()
        ramp_s = self.abort_ramp_samples / self.model.sample_rate
        return True, (f"aborting drive {state.drive_id!r} at sample {playout.played} of {playout.length}; "
                      f"ramping the drive to zero over {ramp_s:g} s")

    def close(self) -> None:
        """Shutting down: abort the playout in flight and stop pacing it in real time."""
        self._hurry.set()
        self.abort("aborted: rig shutting down")
        if self.watch is not None:
            self.watch.close()

    def renew(self, drive_id: str, elapsed_s: float) -> None:
        """A lease on a drive from its requester (rig/playout_lease): its seconds since it sent the
        drive, or < 0 when it gave the drive up."""
        self.leases.renew(drive_id, elapsed_s)

    def receipt_time(self) -> float:
        """The time to take a drive arriving now as received at (earlier right after a stall)."""
        return self.watch.receipt_time() if self.watch is not None else time.monotonic()

    # -- drives --------------------------------------------------------------------------
    def addressed(self, req: DriveRequest) -> bool:
        """Whether a drive is addressed to this rig; warns once per drive id when it is not.

        Parameters
        ----------
        req : DriveRequest
            The drive.

        Returns
        -------
        bool
            ``req.rig_name == rig_name`` (an empty name is addressed to no rig).
        """
        if req.rig_name == self.rig_name:
            return True
        with self._lock:
            first = req.drive_id not in self._ignored
            self._ignored[req.drive_id] = None
            if len(self._ignored) > 256:
                self._ignored.popitem(last=False)
        if first:
            to = f"rig {req.rig_name!r}" if req.rig_name else "no rig (rig_name is empty)"
            self.log.warning(f"ignoring drive {req.drive_id!r}: addressed to {to}; this rig is {self.rig_name!r}")
        return False

    def handle(self, req: DriveRequest) -> Optional[Outcome]:
        """Answer a drive (plays it on the calling thread).

        Parameters
        ----------
        req : DriveRequest
            The drive.

        Returns
        -------
        Outcome or None
            The answer; None when the drive is addressed to another rig (not answered).
        """
        if not self.addressed(req):
            return None
        cached = self._cache.get(req.drive_id)
        if cached is not None:
            self.log.info(f"drive {req.drive_id!r} was played already: answering from the cache")
            return replace(cached, request=req, from_cache=True)
        state = self.snapshot()
        if state.state in (TRIPPED, FAULT):
            return self._rejected(req, f"rig is {state.state} ({state.reason}); call rig/reset first")
        drive, why = validate_drive(req, self.model)
        if drive is None:
            return self._rejected(req, why)
        stale = stale_reason(req, self.leases, self.watch)
        if stale:
            return self._rejected(req, f"not played: {stale}")
        outcome = self._play(req, drive)
        if outcome.result != REJECTED:
            self._cache[req.drive_id] = outcome
            while len(self._cache) > self._cache_size or (
                    len(self._cache) > 1 and self._cached_bytes() > self._cache_bytes):
                self._cache.popitem(last=False)
        return outcome

    def _cached_bytes(self) -> int:
        return sum(o.response.nbytes + o.drive_played.nbytes for o in self._cache.values())

    def _rejected(self, req: DriveRequest, why: str) -> Outcome:
        self.log.warning(f"drive {req.drive_id!r} rejected: {why}")
        return Outcome(req, REJECTED, why, response=np.zeros((0, len(self.model.responses))))

    def _play(self, req: DriveRequest, drive: np.ndarray) -> Outcome:
        """Play a validated drive block by block; the state machine around it."""
        try:
            playout = self.model.start_playout(drive)
        except InterlockTrip as trip:     # a drive limit: nothing played
            return self._tripped(req, trip, np.zeros((0, drive.shape[1])), drive.shape[0])
        except Exception as exc:  # a model failure must not kill the controller: fault
            return self._fault(req, exc)
        with self._lock:
            self._abort.clear()
            self._current = playout
        self._set(state=PLAYING, reason="", channel="", drive_id=req.drive_id, progress=0.0)
        self.log.info(f"playing drive {req.drive_id!r}: {drive.shape[0]} samples")
        try:
            self._run(req, playout)
        except InterlockTrip as trip:
            return self._tripped(req, trip, playout.drive[:playout.played], drive.shape[0])
        except Exception as exc:
            return self._fault(req, exc)
        finally:
            with self._lock:
                self._current = None
        if playout.ramp_start is not None:
            a, n = playout.ramp_start, drive.shape[0]
            ramp = playout.length - a
            reason = (f"{self._abort_reason} after {a} of {n} samples; drive ramped to zero over "
                      f"{ramp} samples ({ramp / self.model.sample_rate:g} s)" if ramp else
                      f"{self._abort_reason} before the first sample")
            self.log.warning(f"playout {req.drive_id!r} {reason}")
            self._set(state=IDLE, progress=a / n)
            return Outcome(req, ABORTED, reason, samples_played=a, response=playout.response()[:a],
                           drive_played=playout.drive)
        with self._lock:
            done = self._state.playouts_completed + 1
        self._set(state=IDLE, progress=1.0, playouts_completed=done)
        return Outcome(req, COMPLETED, samples_played=playout.played, response=playout.response(),
                       drive_played=playout.drive)

    def _run(self, req: DriveRequest, playout: Playout) -> None:
        """The block loop: abort check, simulate, pace, stream."""
        t0 = time.monotonic()
        while not playout.done:
            if playout.ramp_start is None and not self._abort.is_set():
                stale = stale_reason(req, self.leases, self.watch)
                if stale:
                    with self._lock:
                        self._abort_reason = f"aborted: {stale}"
                        self._abort.set()
            if self._abort.is_set() and playout.ramp_start is None:
                playout.ramp_down(self.abort_ramp_samples)
                if playout.done:
                    break
            start = playout.played
            try:
                block = playout.advance(self.block_size)
            except InterlockTrip as trip:
                self._emit(req, start, trip.partial_response[start:], playout.length)
                raise
            self._pace(t0, playout.played)
            self._emit(req, start, block, playout.length)
            self._set(notify=False, progress=min(1.0, playout.played / max(1, playout.length)))

    def _pace(self, t0: float, played: int) -> None:
        rtf = self.real_time_factor
        if rtf > 0 and not self._hurry.is_set():
            delay = t0 + played / self.model.sample_rate / rtf - time.monotonic()
            if delay > 0:
                self._hurry.wait(delay)

    def _emit(self, req: DriveRequest, start: int, rows: np.ndarray, total: int) -> None:
        if self.on_block is not None and rows.shape[0]:
            self.on_block(BlockEvent(req.drive_id, start, total, rows))

    def _fault(self, req: DriveRequest, exc: Exception) -> Outcome:
        why = f"internal error: {type(exc).__name__}: {exc}"
        self.log.error(f"playout {req.drive_id!r} failed: {why}")
        self._set(state=FAULT, reason=why, channel="", drive_id=req.drive_id)
        return Outcome(req, REJECTED, why, response=np.zeros((0, len(self.model.responses))))

    def _tripped(self, req: DriveRequest, trip: InterlockTrip, drive_played: np.ndarray, total: int) -> Outcome:
        self.log.error(f"playout {req.drive_id!r} tripped on {trip.channel}: {trip.reason}")
        self._set(state=TRIPPED, reason=trip.reason, channel=trip.channel, drive_id=req.drive_id,
                  progress=trip.samples_played / max(1, total))
        return Outcome(req, TRIPPED, trip.reason, trip.channel, trip.samples_played,
                       response=trip.partial_response, drive_played=drive_played)


class PlayoutWorker:
    """Runs a :class:`PlayoutController` on its own thread: drives queue up, outcomes are handed
    to ``on_outcome`` in order (ignored drives get none).

    Parameters
    ----------
    controller : PlayoutController
        The controller.
    on_outcome : callable
        Called with every :class:`Outcome` (on the worker thread).
    """

    def __init__(self, controller: PlayoutController, on_outcome: Callable[[Outcome], None]) -> None:
        self.controller = controller
        self.on_outcome = on_outcome
        self._queue: "queue.Queue[Optional[DriveRequest]]" = queue.Queue()
        self._thread = threading.Thread(target=self._work, name="rig_sim-playout", daemon=True)
        self._thread.start()

    def submit(self, req: DriveRequest) -> None:
        """Queue a drive (thread-safe).

        Parameters
        ----------
        req : DriveRequest
            The drive.
        """
        self._queue.put(req)

    def _work(self) -> None:
        while True:
            req = self._queue.get()
            if req is None:
                return
            try:
                outcome = self.controller.handle(req)
                if outcome is not None:
                    self.on_outcome(outcome)
            except Exception as exc:  # never let the worker die silently
                self.controller.log.error(f"drive {req.drive_id!r}: {type(exc).__name__}: {exc}")

    def close(self, timeout: float = 10.0) -> None:
        """Abort the playout in flight (answered ABORTED), drop queued drives, join the thread.

        Parameters
        ----------
        timeout : float
            How long to wait for the thread, s.
        """
        try:
            while True:
                self._queue.get_nowait()
        except queue.Empty:
            pass
        self.controller.close()
        self._queue.put(None)
        self._thread.join(timeout=timeout)
