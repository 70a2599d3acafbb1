"""``benchmark_convergence --envelope``: the default against the best fixed classical gain across the lab's settings.

Cases are drawn from the ranges of :data:`rig_sim.core.envelope.RANGES` (sample rate, band,
record length, channels, units, limits that bind, drift, linear or nonlinear; fixed before the
first figures, docs/benchmarks.md). For each case: one identification shared by every method
(the rig's playout 0, so a drifting rig has drifted by the campaign's first playout), then the
default and classical ILC at 0.25 .. 1.0 by 0.125, each on a fresh rig of the same noise seed;
playouts to 1 % in every channel. Every drive a campaign sends is checked against the rig's
drive limits (the rig raises on a crossing, which ends that campaign as a rig failure). Where
the limits bind, the default's final error is compared per channel with the unconstrained
converged drive (the default on the rig without limits) clipped to the limits by hand.
"""
from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from ilc_drivefile.core.campaign import CampaignConfig, identify, run_campaign
from ilc_drivefile.core.campaign.context import make_context
from rig_sim.core.envelope import draw_cases

GAINS = (0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0)


def _first_below(res, tol: float):
    for r in res.iterations:
        if np.all(r.rms_error_pct < tol):
            return r.playouts_total
    return None


def _fresh(case, seed: int, **kw):
    rig = case.make(seed, **kw)
    rig.playouts = 1                   # the identification was playout 0
    return rig


def run_case(case, iterations: int, seed: int) -> dict[str, Any]:
    """Every method on one case (see the module docstring)."""
    target = case.target()
    base = CampaignConfig(band=case.band, max_iterations=iterations, seed=seed)
    est = identify(case.make(seed), base)
    methods = {"default": base, **{f"classical {g:g}": replace(base, method="classical", gain=g) for g in GAINS}}
    out: dict[str, Any] = {}
    for name, cfg in methods.items():
        rig = _fresh(case, seed + 1)
        res = run_campaign(rig, target, cfg, estimate=est)
        out[name] = {"playouts_to_tol": _first_below(res, cfg.tolerance_pct),
                     "final_pct": [round(float(v), 3) for v in res.iterations[-1].rms_error_pct] if res.iterations else None,
                     "errors": [round(float(it.max_rms_error_pct), 3) for it in res.iterations],
                     "failure": None if res.failure is None else res.failure.message, "stop": res.stop_reason,
                     "worst_excess": rig.worst_excess, "last_playout": rig.playouts - 1}
    classical = [(m["playouts_to_tol"], float(n.split()[1])) for n, m in out.items()
                 if n.startswith("classical") and m["playouts_to_tol"] is not None]
    best = min(classical) if classical else None
    row: dict[str, Any] = {"case": case.describe(), "methods": out, "best_classical_gain": best and best[1],
                           "best_classical_playouts": best and best[0]}
    if case.binding:
        row["clipped_by_hand_pct"] = clipped_by_hand(case, target, base, est, seed, out["default"]["last_playout"])
    return row


def clipped_by_hand(case, target: np.ndarray, base: CampaignConfig, est, seed: int, playout: int) -> list[float]:
    """Per channel eq 39 of the unconstrained converged drive (the default on the rig without
    limits), clipped to the limits and played on the rig with them as it is at ``playout`` (where
    the default's last drive was played: a drifting rig has drifted as far)."""
    free = run_campaign(_fresh(case, seed + 1, limits=False), target, base, estimate=est)
    rig = _fresh(case, seed + 1)
    rig.playouts = playout
    lim = rig.drive_limits * (1.0 - 1e-6)
    response = rig.play(np.clip(free.final_drive, -lim, lim))
    return [round(float(v), 3) for v in make_context(target, base, case.sample_rate).rms_error_pct(response)]


def verdict(row: dict[str, Any]) -> str:
    """The default against the best fixed classical gain (and, where limits bind, the clipped drive)."""
    mine = row["methods"]["default"]
    if mine["failure"]:
        return "FAILED"
    best = row["best_classical_playouts"]
    if "clipped_by_hand_pct" in row and best is None:
        worse = [c for c, (a, b) in enumerate(zip(mine["final_pct"], row["clipped_by_hand_pct"])) if a > b + 1e-3]
        return ("limits: no worse than clipped" if not worse
                else f"limits: WORSE than clipped in {len(worse)} of {len(mine['final_pct'])} channels")
    p = mine["playouts_to_tol"]
    if p is None:
        return "not reached" if best is None else "WORSE (not reached)"
    if best is None:
        return "fewer (alone)"
    if p < best:
        return "fewer"
    if p == best:
        return "as many" if best <= 3 else "as many (best > 3)"
    return "WORSE"


def run_envelope(count: int, draw: int, iterations: int, seed: int) -> dict[str, Any]:
    """``count`` cases of draw ``draw``: one row each and a tally; returns the JSON-able result."""
    print(f"Envelope cases (draw {draw}, seed {seed}, {iterations} iterations at most): playouts to 1 % "
          "(identification excluded; - = not reached; where limits bind, the final worst channel % against the "
          "unconstrained converged drive clipped by hand)")
    print("| case | drawn | best fixed classical gain (playouts) | default | limits: default / clipped worst % | verdict |")
    print("|---|---|---|---|---|---|")
    rows, tally = {}, {}
    for case in draw_cases(count, draw):
        t0 = time.perf_counter()
        row = run_case(case, iterations, seed)
        row["seconds"] = round(time.perf_counter() - t0, 1)
        v = verdict(row)
        row["verdict"] = v
        tally[v] = tally.get(v, 0) + 1
        rows[case.name] = row
        mine = row["methods"]["default"]
        best = row["best_classical_playouts"]
        gain = "-" if best is None else f"{row['best_classical_gain']:g} ({best})"
        cell = "-" if mine["playouts_to_tol"] is None else str(mine["playouts_to_tol"])
        lim = (f"{max(mine['final_pct']):.2f} / {max(row['clipped_by_hand_pct']):.2f}"
               if "clipped_by_hand_pct" in row and mine["final_pct"] else "")
        print(f"| {case.name} | {case.describe()} | {gain} | {cell} | {lim} | {v} |", flush=True)
    print("Tally: " + ", ".join(f"{v} {n}" for v, n in sorted(tally.items())))
    return {"rows": rows, "tally": tally, "draw": draw, "count": count}
