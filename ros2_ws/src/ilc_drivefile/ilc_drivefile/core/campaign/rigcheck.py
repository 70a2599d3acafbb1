"""The target against the rig, before anything is played (the runner's first check).

``run_campaign`` takes the target as a samples x channels array, or as a
:class:`~ilc_drivefile.core.records.TimeHistory` (what ``default_target()`` and
``read_time_history`` give). Whatever the rig tells about itself is checked against it here,
so a wrong target is a :class:`~.config.CampaignError` before the identification noise is
played, not a rig failure after it:

* the number of channels against the rig's ``response_channels`` (when it has them);
* a time history's sample rate against the rig's ``sample_rate``;
* a time history's channel names against the rig's ``response_channels``: matched by name
  (put in the rig's order), as ``iterate`` matches a target file.
"""
from __future__ import annotations

from typing import Any, Optional, Sequence

import numpy as np

from ..files import check_against_rig
from ..records import InputError, TimeHistory
from .config import CampaignError


def _rig_names(rig: Any) -> Optional[list[str]]:
    names = getattr(rig, "response_channels", None)
    if names is None:
        return None
    try:
        return [str(n) for n in names]
    except TypeError:
        return None


def _listed(names: Sequence[str], limit: int = 6) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f", ... ({len(names)} in all)" if len(names) > limit else "")


def target_for_rig(target: Any, rig: Any) -> np.ndarray:
    """The target's samples (samples x channels) once they fit the rig; CampaignError otherwise.

    Parameters
    ----------
    target : ndarray or TimeHistory
        The target section. A TimeHistory's sample rate must equal the rig's, and its channels
        are matched to the rig's response channels by name (reordered to the rig's order).
    rig : object
        The rig: ``sample_rate``; optional ``response_channels``.

    Returns
    -------
    ndarray
        The samples, in the rig's response channel order for a TimeHistory.
    """
    names = _rig_names(rig)
    if isinstance(target, TimeHistory):
        if names is None:
            names = list(target.channel_names)
        try:
            matched = check_against_rig(target, names, float(rig.sample_rate))
        except InputError as exc:
            raise CampaignError(f"target: {exc.field}: {exc.problem}") from None
        data = matched.data
    else:
        data = target
    shape = np.shape(data)
    if names is not None and len(shape) == 2 and shape[1] != len(names):
        raise CampaignError(f"target: {shape[1]} channels, the rig has {len(names)} response channels "
                            f"({_listed(names)})")
    return np.asarray(data) if not isinstance(data, np.ndarray) else data
