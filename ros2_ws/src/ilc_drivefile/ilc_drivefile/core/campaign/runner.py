"""The campaign runner: identify, play the initial drive, loop the update strategy, record.

:func:`run_campaign` only loops: the identification and the impedance come from
:mod:`.identify`, each next drive from the update strategy (:mod:`.strategy`, :mod:`.qnilc`),
every playout goes through :class:`~.playouts.RigPort`, and everything that has to be
remembered lives in one :class:`~.state.CampaignState` that observers see after every playout
(``checkpoint``) and that :func:`run_campaign` can start from (``state=``, to resume).
"""
from __future__ import annotations

from dataclasses import replace
from typing import Callable, Optional

import numpy as np

from ..atomic import OutputError
from ..frf import FrfEstimate
from .config import CampaignConfig, CampaignError
from .context import CampaignContext, make_context
from .driveends import zero_ends
from .identify import (campaign_impedance, check_noise_within_limits, drive_channel_count, estimate_from_playout,
                       identification_noise, identification_rms)
from .limitedchannels import (SLOT as LIMITED_SLOT, LimitedChannelsMemory, limited_channels_memory,
                              mark_limited_channels)
from .limits import LimitGuard, LimitScale, at_limit_windows, band_kernel, flank_samples
from .playouts import Rig, RigFailure, RigPort
from .qnilc import QnilcStrategy
from .rigcheck import target_for_rig
from .results import CampaignResult, Failure, IterationRecord, Observer, Observers, Playout
from .signoff import SignOffError, evaluate
from .state import CampaignState
from .strategy import ClassicalStrategy, PlayoutRequest, UpdateStrategy

StopCheck = Callable[[], Optional[str]]
#: a step a predicted response limit scales below this fraction is not played: the campaign stops there
MIN_LIMIT_SCALE = 0.02


def memory_types(config: CampaignConfig) -> dict[str, type]:
    """The memory slots the strategy of ``config`` keeps (slot name -> its dataclass; none for classical)."""
    own = QnilcStrategy.memory_types(config.qnilc) if config.method == "qnilc" else {}
    return {**own, LIMITED_SLOT: LimitedChannelsMemory}


def make_strategy(config: CampaignConfig, ctx: CampaignContext) -> UpdateStrategy:
    """The update strategy of ``config.method``."""
    if config.method == "classical":
        return ClassicalStrategy(config.gain)
    return QnilcStrategy(config.qnilc, ctx)


class _Stopped(Exception):
    """Raised inside the loop when the stop check asks the campaign to stop."""


class CampaignRunner:
    """One campaign on one rig (see :func:`run_campaign`)."""

    def __init__(self, rig: Rig, target: np.ndarray, config: CampaignConfig, *,
                 estimate: Optional[FrfEstimate] = None, state: Optional[CampaignState] = None,
                 keep_histories: bool = False, stop: Optional[StopCheck] = None,
                 initial_drive: Optional[np.ndarray] = None) -> None:
        """Check everything that can be checked before a playout (CampaignError otherwise)."""
        self.cfg = config
        self.rig = rig
        self.ctx = make_context(target_for_rig(target, rig), config, rig.sample_rate)
        try:
            config.signoff.tolerances(config.tolerance_pct, self.ctx.target.shape[1])
        except SignOffError as exc:
            raise CampaignError(str(exc)) from None
        self.obs: Observer = Observer()
        self.port = RigPort(rig, self.obs)
        self.keep_histories = keep_histories
        self.stop = stop or (lambda: None)
        self.strategy = make_strategy(config, self.ctx)
        self.result = CampaignResult(config=config, sample_rate=self.ctx.sample_rate)
        self.state = state if state is not None else self._new_state(estimate)
        self._bind_memory()
        self._restore_history()
        self.noise: Optional[np.ndarray] = None
        if self.state.phase == "identify":
            self.noise = self._identification_noise(rig)   # checked before anything is played
        self.num_drives = self._num_drives(rig)
        self.initial_drive = self._check_initial_drive(initial_drive)
        self.guard = LimitGuard(getattr(rig, "drive_limits", None), getattr(rig, "response_limits", None))
        self.flank = flank_samples(self.ctx.sample_rate, self.ctx.band[1])
        self.kernel = band_kernel(self.ctx.sample_rate, self.ctx.band[1])

    # -- set-up (everything checked before the first playout) ----------------------------
    def _new_state(self, estimate: Optional[FrfEstimate]) -> CampaignState:
        state = CampaignState(rng_state=np.random.default_rng(self.cfg.seed).bit_generator.state)
        if estimate is not None:
            state.estimate = estimate
            state.phase = "initial"
        return state

    def _bind_memory(self) -> None:
        """A resumed state's strategy memory checked against the strategy's parts (CampaignError otherwise)."""
        bind = getattr(self.strategy, "bind", None)
        if bind is None:
            return
        try:
            bind(self.state)
        except ValueError as exc:
            raise CampaignError(f"checkpoint: {exc}") from None

    def _restore_history(self) -> None:
        """A resumed campaign's result covers the whole campaign: its iterations so far."""
        st = self.state
        for h in st.history:
            self.result.iterations.append(IterationRecord(
                iteration=int(h["k"]), rms_error_pct=np.asarray(h["rms_error_pct"], dtype=np.float64),
                gain=float(h["gain"]), accepted=True, playouts=dict(h["playouts"]), signoff=h.get("signoff")))
        if self.result.iterations and st.drive is not None and st.response is not None:
            self.result.iterations[-1].drive = st.drive
            self.result.iterations[-1].response = st.response[self.ctx.section]

    def _identification_noise(self, rig: Rig) -> np.ndarray:
        n_drive = drive_channel_count(rig, default=self.ctx.target.shape[1])
        rms = identification_rms(self.cfg, rig, n_drive)
        rng = np.random.default_rng()
        rng.bit_generator.state = self.state.rng_state
        noise = identification_noise(self.cfg, self.ctx.sample_rate, rms, rng)
        check_noise_within_limits(noise, getattr(rig, "drive_limits", None))
        self.next_rng_state = rng.bit_generator.state
        return noise

    def _num_drives(self, rig: Rig) -> int:
        est = self.state.estimate
        m = self.ctx.target.shape[1]
        if est is not None:
            if est.frf.shape[1] != m:
                raise CampaignError(f"estimate: FRF of {est.frf.shape[1]} responses for a target of {m} channels")
            n = int(est.frf.shape[2])
            rig_n = drive_channel_count(rig, default=n)
            if rig_n != n:
                raise CampaignError(f"estimate: FRF of {n} drives for a rig of {rig_n} drive channels")
            return n
        return int(self.noise.shape[1]) if self.noise is not None else drive_channel_count(rig, default=m)

    def _check_initial_drive(self, drive: Optional[np.ndarray]) -> Optional[np.ndarray]:
        """A given first drive: as played (target plus lead-in/out) or the target section only."""
        if drive is None:
            return None
        u = np.asarray(drive, dtype=np.float64)
        n, sec = self.ctx.num_samples, self.ctx.target.shape[0]
        if u.ndim != 2 or u.shape[1] != self.num_drives or u.shape[0] not in (n, sec):
            raise CampaignError(f"initial drive: shape {u.shape}, expected ({n}, {self.num_drives}) as played "
                                f"or ({sec}, {self.num_drives}) for the target section")
        if not np.all(np.isfinite(u)):
            raise CampaignError("initial drive: contains NaN or Inf")
        if u.shape[0] == sec and n != sec:
            full = np.zeros((n, self.num_drives))
            full[self.ctx.section] = u
            u = full * self.ctx.taper[:, None]
        u = zero_ends(u, self.ctx.taper)
        limits = getattr(self.rig, "drive_limits", None)
        if limits is not None and len(limits) == u.shape[1]:
            over = np.flatnonzero(np.max(np.abs(u), axis=0) > np.asarray(limits, dtype=np.float64))
            if over.size:
                c = int(over[0])
                raise CampaignError(f"initial drive: drive channel {c + 1} peaks at {np.abs(u[:, c]).max():.6g}, "
                                    f"beyond the rig's limit {float(limits[c]):.6g}")
        return u

    # -- one playout ------------------------------------------------------------------------
    def _as_played(self, request: PlayoutRequest) -> PlayoutRequest:
        """The request with its drive starting and ending at exactly zero (:mod:`.driveends`): the
        one place where a step made in the frequency domain after the taper gets its ends back."""
        drive = zero_ends(request.drive, self.ctx.taper)
        return request if drive is request.drive else replace(request, drive=drive)

    def _limit(self, request: PlayoutRequest) -> Optional[PlayoutRequest]:
        """The request kept inside the rig's limits (:mod:`.limits`: projected where a limit binds;
        None: a step a predicted response limit scales to nothing)."""
        st, ctx = self.state, self.ctx
        now = st.drive if st.drive is not None else np.zeros_like(request.drive)
        if self.guard.needs_estimate:
            self._guard_frf()
        proj = self.guard.project(now, request.drive, st.response, ctx.taper, self.kernel)
        lim = proj.limit
        if not lim.limited:
            return request
        name = limit_channel_name(self.rig, lim)
        self.result.limited.append({"purpose": request.purpose, "iteration": int(request.iteration),
                                    "kind": lim.kind, "channel": name, "scale": float(lim.scale),
                                    "samples": limit_samples_by_name(self.rig, lim)})
        self.obs.step_limited(request.purpose, request.iteration, lim, name)
        if lim.scale < MIN_LIMIT_SCALE:
            st.finish(f"limit: the {request.purpose} step of iteration {request.iteration} would cross the "
                      f"{lim.kind} limit of {name} (scale {lim.scale:.3g})")
            return None
        projected = replace(request, drive=proj.drive)
        return projected if lim.scale >= 1.0 else self.strategy.rescale(ctx, st, projected, lim.scale)

    def _guard_frf(self) -> None:
        """Give the limit guard G and Z of the identification (once)."""
        st, ctx = self.state, self.ctx
        if st.estimate is not None and not self.guard.has_frf:
            self.guard.use_estimate(st.estimate, ctx.sample_rate, ctx.num_samples, self.cfg.band, self.cfg.rcond)

    def _limited_channels(self) -> None:
        """After an accepted iteration: the drives at their limits and the responses only they
        correct, for the next steps (:mod:`.limitedchannels`)."""
        st = self.state
        mark_limited_channels(limited_channels_memory(st), st.drive, st.response, self.guard.drive_limits,
                              self._free_share)

    def _free_share(self, limited: np.ndarray, response: np.ndarray) -> np.ndarray:
        """The guard's free share, its FRF made on first use (no FRF: every response free)."""
        self._guard_frf()
        return self.guard.free_share(limited, response) if self.guard.has_frf else np.ones(response.shape[1])

    def _play(self, purpose: str, iteration: int, drive: np.ndarray) -> Playout:
        reason = self.stop()
        if reason:
            raise _Stopped(reason)
        response, seconds = self.port.play(purpose, iteration, drive, self.ctx.target.shape[1])
        return Playout(purpose, iteration, drive, response, seconds)

    def _done(self, playout: Playout) -> None:
        """Count a finished playout under its final purpose and tell the observers."""
        self.state.playouts[playout.purpose] = self.state.playouts.get(playout.purpose, 0) + 1
        self.obs.playout_done(playout)
        if playout.purpose == "rejected":
            self.obs.playout_rejected(playout)

    def _accept(self, k: int, gain: float) -> None:
        """Record the accepted iteration k (state.drive/response hold it); stop when done."""
        st, ctx = self.state, self.ctx
        assert st.drive is not None and st.response is not None
        err = ctx.rms_error_pct(st.response)
        signoff = evaluate(self.cfg.signoff, self.cfg.tolerance_pct, ctx.target, st.response[ctx.section], err)
        converged = signoff["held"]
        st.converged = converged
        st.history.append({"k": int(k), "rms_error_pct": [float(v) for v in err], "gain": float(gain),
                           "playouts": dict(st.playouts), "signoff": signoff})
        rec = IterationRecord(iteration=k, rms_error_pct=err, gain=float(gain), accepted=True, playouts=dict(st.playouts),
                              drive=st.drive, response=st.response[ctx.section], signoff=signoff)
        if self.result.iterations and not self.keep_histories:
            prev = self.result.iterations[-1]
            prev.drive = prev.response = None   # memory stays flat over iterations
        self.result.iterations.append(rec)
        self.obs.iteration_done(rec, converged)
        if converged:
            st.finish("converged")
        elif k >= self.cfg.max_iterations:
            st.finish(f"iteration limit ({self.cfg.max_iterations}) reached")

    # -- the phases -------------------------------------------------------------------------
    def _identify(self) -> None:
        assert self.noise is not None
        pl = self._play("identification", -1, self.noise)
        self.state.estimate = estimate_from_playout(pl.drive, pl.response, self.ctx.sample_rate, self.cfg)
        self.state.rng_state = self.next_rng_state
        self.state.phase = "initial"
        self._done(pl)
        self.obs.identification_done(self.state.estimate)

    def _ensure_impedance(self) -> None:
        """Z of the identification (eq 2) unless the state already has one (a resumed Broyden campaign's)."""
        st = self.state
        if st.impedance is None and st.estimate is not None:
            st.impedance = campaign_impedance(st.estimate, self.cfg, self.ctx.sample_rate, self.ctx.num_samples)

    def _initial(self) -> None:
        st, ctx = self.state, self.ctx
        assert st.estimate is not None
        self._ensure_impedance()
        assert st.impedance is not None
        ctx.hold_target_spectrum(st.impedance.lines.shape[0])   # for u0 and the strategy's start
        try:
            self._initial_playout()
        finally:
            ctx.release_target_spectrum()

    def _initial_playout(self) -> None:
        st, ctx = self.state, self.ctx
        assert st.impedance is not None
        if self.initial_drive is not None:
            u0 = self.initial_drive      # its ends faded to zero by _check_initial_drive
        else:
            z = st.impedance
            u0 = self.cfg.initial_level * z.apply_spectrum(ctx.target_lines(z.lines.shape[0])) * ctx.taper[:, None]
            req = self._limit(PlayoutRequest("initial", 0, u0))
            if req is None:
                return
            u0 = req.drive
        pl = self._play("initial", 0, u0)
        st.drive, st.response, st.iteration, st.phase = u0, pl.response, 0, "iterate"
        self._done(pl)
        self.strategy.start(ctx, st, from_rest=self.initial_drive is None)
        self._accept(0, float("nan"))

    def _iterate_once(self) -> None:
        req: Optional[PlayoutRequest] = self.strategy.next_playout(self.ctx, self.state)
        if req is not None:
            req = self._limit(self._as_played(req))
        if req is None:
            return                                   # no descent, or the limits leave no step
        pl = self._play(req.purpose, req.iteration, req.drive)
        outcome = self.strategy.on_response(self.ctx, self.state, req, pl.response)
        pl.purpose = outcome.purpose
        self._done(pl)
        if outcome.accepted:
            self._limited_channels()
            self._accept(req.iteration, outcome.gain)

    def run(self, observer: Optional[object] = None) -> CampaignResult:
        """Run until converged, the iteration limit, no descent, a failure or a stop."""
        self.obs = observer if isinstance(observer, Observers) else Observers(observer)
        self.port = RigPort(self.rig, self.obs)
        st = self.state
        if st.phase not in ("identify", "initial"):
            self._ensure_impedance()      # a checkpoint of a method that never updates Z does not store it
        try:
            while not st.done:
                if st.phase == "identify":
                    self._identify()
                elif st.phase == "initial":
                    self._initial()
                else:
                    self._iterate_once()
                self.obs.checkpoint(st)
        except RigFailure as exc:
            reason = self.stop()
            self._fail("stopped" if reason else "rig", f"{reason}; {exc}" if reason else str(exc))
        except _Stopped as exc:
            self._fail("stopped", str(exc))
        except OSError as exc:   # an observer could not write (OutputError, or ENOSPC from a writer)
            self._fail("output", f"output: {exc if isinstance(exc, OutputError) else (exc.strerror or exc)}")
        return self._result()

    def _fail(self, kind: str, message: str) -> None:
        self.result.failure = Failure(kind, message)
        self.state.stop_reason = message

    def _result(self) -> CampaignResult:
        res, st = self.result, self.state
        res.playouts = dict(st.playouts)
        res.estimate = st.estimate
        res.converged = st.converged
        res.stop_reason = st.stop_reason
        if res.iterations:
            last = res.iterations[-1]
            res.final_drive, res.final_response = last.drive, last.response
        if st.drive is not None and st.response is not None and self.result.limited:
            res.limits = limits_report(self.ctx, st.drive, st.response, self.guard.drive_limits,
                                       self.guard.response_limits, self.flank, getattr(self.rig, "drive_channels", None),
                                       getattr(self.rig, "response_channels", None))
            if res.limits["binding"] and not res.converged and res.failure is None:
                res.stop_reason = f"{res.stop_reason}; {res.limits['summary']}"
        return res


def limit_channel_name(rig: object, lim: LimitScale) -> str:
    """The rig's name of the channel a limit bound on (drive or predicted response)."""
    names = getattr(rig, "drive_channels" if lim.kind == "drive" else "response_channels", None)
    if names is not None and 0 <= lim.channel < len(names):
        return str(names[lim.channel])
    return f"{lim.kind} channel {lim.channel + 1}"


def limit_samples_by_name(rig: object, lim: LimitScale) -> dict[str, int]:
    """Per channel name (drive and predicted response), the samples beyond its limit in the proposal."""
    out: dict[str, int] = {}
    for kind, counts in lim.samples.items():
        for c, n in counts.items():
            out[limit_channel_name(rig, replace(lim, kind=kind, channel=c))] = int(n)
    return out


def limits_report(ctx: CampaignContext, drive: np.ndarray, response: np.ndarray, drive_limits: Optional[np.ndarray],
                  response_limits: Optional[np.ndarray], flank: int, drive_names: Optional[list] = None,
                  response_names: Optional[list] = None) -> dict:
    """Where the final drive (or its response) sits at its limits and how much of the error left
    is theirs: per channel the samples at its limit (a response within 1 % of it); per response
    channel the share (%) of its squared error (eq 39's) within ``flank`` samples of them."""
    d_names = drive_names or [f"drive channel {c + 1}" for c in range(drive.shape[1])]
    r_names = response_names or [f"response channel {c + 1}" for c in range(response.shape[1])]
    at = at_limit_windows(drive, drive_limits, flank, tolerance=1e-3)
    channels = _at_limit(drive, drive_limits, d_names, 1e-3)
    sec = response[ctx.section]
    if response_limits is not None and np.size(response_limits) == response.shape[1]:
        channels.update(_at_limit(sec, response_limits, r_names, 1e-2))
        near = np.zeros(response.shape[0], dtype=bool)
        near[ctx.section] = at_limit_windows(sec, response_limits, flank, tolerance=1e-2)
        at |= near
    e = ctx.error(response)
    total = np.einsum("ij,ij->j", e, e)
    inside = np.einsum("ij,ij->j", e[at], e[at]) if at.any() else np.zeros(e.shape[1])
    share = {str(r_names[c]): round(float(100.0 * inside[c] / total[c]) if total[c] > 0 else 0.0, 2)
             for c in range(e.shape[1])}
    summary = ""
    if channels:
        worst = max(share, key=share.get)
        summary = (f"the limits bind on {', '.join(f'{k} ({v} samples)' for k, v in channels.items())}; "
                   f"{share[worst]:.1f} % of the error left in {worst} lies where they do")
    return {"binding": bool(channels), "channels_at_limit": channels, "error_share_pct": share, "summary": summary}


def _at_limit(x: np.ndarray, limits: Optional[np.ndarray], names: list, tolerance: float) -> dict[str, int]:
    """Per channel name, the samples of ``x`` within ``tolerance`` of its limit (channels with none left out)."""
    if limits is None or np.size(limits) != x.shape[1]:
        return {}
    lim = np.asarray(limits, dtype=np.float64)
    out = {}
    for c in range(x.shape[1]):
        n = int(np.count_nonzero(np.abs(x[:, c]) >= lim[c] * (1.0 - tolerance)))
        if n:
            out[str(names[c])] = n
    return out


def run_campaign(rig: Rig, target: np.ndarray, config: Optional[CampaignConfig] = None,
                 observer: Optional[Observer] = None, estimate: Optional[FrfEstimate] = None, *,
                 state: Optional[CampaignState] = None, keep_histories: bool = False,
                 stop: Optional[StopCheck] = None, initial_drive: Optional[np.ndarray] = None) -> CampaignResult:
    """Develop a drive file for ``target`` (samples x channels) on ``rig``.

    Identification (white-pink noise, H1), impedance by SVD (eq 2), initial drive
    u0 = level Z r, then classical (eq 3) or QNILC (eqs 19, 22-26) iterations until every
    channel's relative RMS error (eq 39) is below the tolerance, or the iteration limit.

    Parameters
    ----------
    rig : Rig
        ``sample_rate`` and ``play(drive) -> response``; optional ``drive_limits``,
        ``drive_channels``, ``name``; ``play`` may take ``purpose=`` and ``iteration=``.
    target : ndarray or TimeHistory
        The target section, samples x response channels; checked against the rig's
        ``response_channels`` (their number; a TimeHistory's names, matched by name) and
        ``sample_rate`` (a TimeHistory's) before anything is played (:mod:`.rigcheck`).
    config : CampaignConfig
        Default ``CampaignConfig()`` (QNILC ``complex-band``, as ``iterate``).
    observer : Observer
        Hooks called as the campaign goes (playouts, identification, iterations, checkpoints).
    estimate : FrfEstimate
        An earlier identification of the same rig: the identification playout is skipped.
    state : CampaignState
        A checkpointed state to continue from (the playout it was waiting for is played).
    keep_histories : bool
        Keep every iteration's drive and response in ``result.iterations`` (default: only the
        last one's, so memory does not grow with the iterations).
    stop : callable
        Called before every playout; a non-empty string it returns stops the campaign
        (failure kind ``stopped``). Also consulted when the rig fails, to tell an abort.
    initial_drive : ndarray
        Play this first (a drive developed earlier: as played, or the target section only)
        instead of u0 = level Z r; it must be inside the rig's drive limits.

    Returns
    -------
    CampaignResult
        Every accepted iteration, the playout counts, the final drive. A rig that fails
        (raises, NaN/Inf, wrong shape), an observer that cannot write (OutputError) or a stop
        ends the campaign with ``result.failure`` set and every completed iteration kept.
        Configuration and target errors (a target that does not fit the rig's channels or
        sample rate included) raise :class:`CampaignError` before anything is played.
        A drive that would cross the rig's ``drive_limits`` (or whose response predicted
        through the FRF would cross its ``response_limits``) is projected onto the limits before it is
        played (observer hook ``step_limited``; :mod:`.limits`).
    """
    cfg = config or CampaignConfig()
    if not isinstance(cfg, CampaignConfig):
        raise CampaignError(f"config: expected CampaignConfig, got {type(cfg).__name__}")
    runner = CampaignRunner(rig, target, cfg, estimate=estimate, state=state, keep_histories=keep_histories,
                            stop=stop, initial_drive=initial_drive)
    return runner.run(observer)
