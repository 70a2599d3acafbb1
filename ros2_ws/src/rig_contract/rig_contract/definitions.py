"""Message constants read from ``.msg`` definition text, for readers without the message packages.

A campaign record's ``ros2msg`` schemas carry the definitions, so a reader of the record
(``runs``) can take the purpose codes from the record itself; this module imports nothing
from ROS.
"""
from __future__ import annotations

import re

_CONSTANT = re.compile(r"^\s*[a-z0-9_]+\s+([A-Z][A-Z0-9_]*)\s*=\s*(-?\d+)\s*(?:#.*)?$", re.MULTILINE)


def constants_from_definition(text: str, prefix: str) -> dict[str, int]:
    """``{name.lower(): value}`` of the constants ``PREFIX_NAME = value`` in a ``.msg`` text.

    For readers of a record (whose ``ros2msg`` schemas carry the definitions) that run
    without the message packages; with them, use the dictionaries of this module.
    """
    out = {}
    for name, value in _CONSTANT.findall(text):
        if name.startswith(prefix):
            out[name[len(prefix):].lower()] = int(value)
    return out
