"""A short full-vehicle campaign in-process: 12x12 identification, QNILC, errors that fall."""
from __future__ import annotations

import numpy as np

from ilc_drivefile.core.campaign import CampaignConfig, identify, run_campaign
from ilc_drivefile.core.signals import cosine_taper
from ilc_drivefile.core.targets import full_vehicle_target
from rig_sim.core.registry import make_rig


def test_a_short_full_vehicle_campaign_reduces_the_error_in_every_channel():
    target = full_vehicle_target()
    fs = target.sample_rate
    excerpt = target.data[int(4 * fs):int(12 * fs)]              # 8 s: end of braking, traction, lane change
    excerpt = excerpt * cosine_taper(excerpt.shape[0], int(0.5 * fs))[:, None]
    cfg = CampaignConfig(identification_s=48.0, max_iterations=3)   # 23 H1 averages for 12 drives
    est = identify(make_rig("full_vehicle", seed=0), cfg)
    assert est.frf.shape[1:] == (12, 12)
    res = run_campaign(make_rig("full_vehicle", seed=1), excerpt, cfg, estimate=est)
    errors = np.array([r.rms_error_pct for r in res.iterations])
    assert errors.shape == (4, 12) and not res.failed
    worst = errors.max(axis=1)
    assert np.all(np.diff(worst) < 0), worst                     # falls every iteration
    assert np.all(errors[-1] < 0.1 * errors[0]), errors[-1]     # and by 10x in every channel
    assert res.final_drive.shape[1] == 12
