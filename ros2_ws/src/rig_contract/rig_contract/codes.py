"""The constants of the rig messages by name, taken from the message classes themselves.

``PURPOSE_CODES["iteration"] == TimeHistory.PURPOSE_ITERATION`` and so on: the numbers live in
``rig_msgs/msg/*.msg`` only; everything else looks them up here (or, for a record read
without the messages, in the record's own schema text with
:func:`rig_contract.definitions.constants_from_definition`).
"""
from __future__ import annotations

from rig_msgs.msg import PlayoutResult, RigStatus, TimeHistory


def _by_prefix(cls: type, prefix: str) -> dict[str, int]:
    """``{name.lower(): value}`` of the class constants ``PREFIX_NAME``."""
    out = {}
    for attr in dir(cls):
        if attr.startswith(prefix) and attr.isupper():
            out[attr[len(prefix):].lower()] = int(getattr(cls, attr))
    return dict(sorted(out.items(), key=lambda kv: kv[1]))


#: purpose name -> TimeHistory.PURPOSE_* ("identification", "initial", "estimating",
#: "iteration", "rejected", "target", "unspecified")
PURPOSE_CODES: dict[str, int] = _by_prefix(TimeHistory, "PURPOSE_")
PURPOSE_NAMES: dict[int, str] = {v: k for k, v in PURPOSE_CODES.items()}
#: kind name -> TimeHistory.KIND_* ("drive", "response", "target")
KIND_CODES: dict[str, int] = _by_prefix(TimeHistory, "KIND_")
#: result name -> PlayoutResult.RESULT_* ("completed", "tripped", "rejected", "aborted")
RESULT_CODES: dict[str, int] = _by_prefix(PlayoutResult, "RESULT_")
RESULT_NAMES: dict[int, str] = {v: k for k, v in RESULT_CODES.items()}
#: state name -> RigStatus.STATE_* ("idle", "playing", "tripped", "fault")
STATE_CODES: dict[str, int] = _by_prefix(RigStatus, "STATE_")
STATE_NAMES: dict[int, str] = {v: k for k, v in STATE_CODES.items()}
