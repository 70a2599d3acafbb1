"""The ``ros2msg`` schema text of a message type, with its dependencies, as rosbag2 writes it.

A schema is the ``.msg`` file from the ament index (``share/<pkg>/msg/<Type>.msg``) followed,
for each non-primitive dependency not yet written (depth first, sorted, each once), by a
newline, a line of exactly 80 ``=``, a line ``MSG: pkg/Type`` and its definition: the
concatenation rosbag2's MCAP storage writes, which Foxglove and ``mcap_ros2`` decode.
"""
from __future__ import annotations

import functools
import os
import re
from pathlib import Path

SCHEMA_ENCODING = "ros2msg"
DELIMITER = "=" * 80 + "\n"

# rosbag2_storage_mcap's rule: a field type at the start of a line, primitives excluded
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
               "int32", "uint32", "int64", "uint64", "string", "wstring"}


def split_type(type_name: str) -> tuple[str, str]:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``(pkg, Type)``; ValueError otherwise."""
    m = re.match(r"^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$", type_name)
    if not m:
        raise ValueError(f"invalid message type name {type_name!r} (expected pkg/Type or pkg/msg/Type)")
    return m.group(1), m.group(2)


def _share_dir(package: str) -> Path:
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(package))
    except Exception:  # no ament index module or package: look along AMENT_PREFIX_PATH by hand
        for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
            if prefix and (Path(prefix) / "share" / package).is_dir():
                return Path(prefix) / "share" / package
    raise LookupError(f"package {package!r} not found in the ament index")


def msg_file(package: str, name: str) -> Path:
    """``share/<package>/msg/<name>.msg`` from the ament index (AMENT_PREFIX_PATH)."""
    path = _share_dir(package) / "msg" / f"{name}.msg"
    if not path.is_file():
        raise LookupError(f"no message definition {path}")
    return path


def msg_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a .msg text as ``pkg/Type``, sorted (rosbag2's std::set)."""
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        if "/" not in t:
            t = "std_msgs/Header" if t == "Header" else f"{package}/{t}"
        deps.add(t)
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of a type (see the module docstring); ends with a newline."""
    seen: set[str] = set()

    def append(name: str) -> str:
        package, short = split_type(name)
        text = msg_file(package, short).read_text(encoding="utf-8")
        out = text
        for dep in msg_dependencies(text, package):
            key = "/".join(split_type(dep))
            if key in seen:
                continue
            seen.add(key)
            out += "\n" + DELIMITER + f"MSG: {dep}\n" + append(dep)
        return out

    result = append(type_name)
    return result if result.endswith("\n") else result + "\n"
