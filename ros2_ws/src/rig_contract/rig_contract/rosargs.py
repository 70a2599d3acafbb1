"""The command line of the suite's executables (``iterate``, ``rig_sim``), before and after rclpy.

What both nodes need before anything starts, so that no typing mistake plays a drive or
starts a rig:

* :func:`split_args` separates the program's own arguments from the ROS arguments
  (``--ros-args ... [--]``); :func:`wants_help` sees ``-h``/``--help`` among the former;
* :func:`help_text` is the parameter table (name, type, default, meaning) from the rows the
  node declares its parameters from;
* :func:`check_ros_args` answers malformed ROS arguments and params files with one line
  (``-p`` without ``NAME:=VALUE``, a params file that cannot be read or is not valid YAML of
  ``node: {ros__parameters: {...}}`` blocks); :func:`init` calls ``rclpy.init`` with rcl's own
  console line silenced and turns whatever else it refuses into one line;
* :func:`params_file_blocks` finds a params file without any block for this node (refused:
  its parameters would all be ignored) and the blocks of other nodes (a warning each, except
  for the suite's other node);
* :func:`unknown_overrides` lists the parameter values given to a node that it does not
  declare, each with the closest declared name (:func:`closest`).
"""
from __future__ import annotations

import difflib
import os
import textwrap
from dataclasses import dataclass
from typing import Any, Iterable, Optional, Sequence

#: ROS argument flags that take a value, and those that do not (rcl's arguments.c)
VALUE_FLAGS = {"-p", "--param", "-r", "--remap", "--params-file", "--log-level", "--log-file-name", "-e",
               "--enclave", "--log-config-file"}
SWITCH_FLAGS = {"--enable-stdout-logs", "--disable-stdout-logs", "--enable-rosout-logs", "--disable-rosout-logs",
                "--enable-external-lib-logs", "--disable-external-lib-logs", "--enable-log-color",
                "--disable-log-color"}
#: parameters rclpy declares on every node itself
RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")
#: the nodes of this suite: a params file may hold a block for each (the other's is not a mistake)
SUITE_NODES = ("ilc_drivefile", "rig_sim")


class ArgumentError(ValueError):
    """A bad command-line argument or params file: ``str()`` is the one line to print."""


@dataclass(frozen=True)
class Row:
    """One line of the parameter table."""

    name: str
    kind: str
    default: Any
    meaning: str


def split_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(the program's own arguments, the ROS arguments) of ``argv`` (without the program name).

    ROS arguments are those after ``--ros-args`` up to a lone ``--`` (several sections allowed).
    """
    own: list[str] = []
    ros: list[str] = []
    inside = False
    for a in argv:
        if a == "--ros-args":
            inside = True
        elif inside and a == "--":
            inside = False
        elif inside:
            ros.append(a)
        else:
            own.append(a)
    return own, ros


def wants_help(own: Sequence[str]) -> bool:
    """Whether the program's own arguments ask for help."""
    return any(a in ("-h", "--help") for a in own)


def closest(name: str, known: Iterable[str]) -> str:
    """The known name closest to ``name`` (difflib), or "" when none is close."""
    found = difflib.get_close_matches(name, list(known), n=1, cutoff=0.5)
    return found[0] if found else ""


def did_you_mean(name: str, known: Iterable[str]) -> str:
    near = closest(name, known)
    return f" (did you mean {near}?)" if near else ""


#: ParameterType codes (rcl_interfaces/msg/ParameterType) of the kinds the suite declares
_TYPES = {bool: 1, int: 2, float: 3, str: 4, list: 8}
_TYPE_NAMES = {1: "bool", 2: "integer", 3: "double", 4: "string", 8: "double[]"}


def ros_type(kind: Any) -> int:
    """The ParameterType code of a Python kind (``float``, or a kind name "float", "float_list" ...)."""
    if isinstance(kind, str):
        kind = {"float": float, "int": int, "str": str, "bool": bool, "float_list": list}[kind]
    return _TYPES[kind]


def type_name(code: int) -> str:
    """The name ``--help`` prints for a ParameterType code."""
    return _TYPE_NAMES.get(int(code), "any")


def _plain(value: Any) -> str:
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


def help_text(prog: str, summary: str, rows: Sequence[Row], node_name: str, epilog: str = "",
              width: int = 100) -> str:
    """``--help``: usage, what the program does, the parameter table, and ``epilog``."""
    name_w = max(len(r.name) for r in rows)
    kind_w = max(len(r.kind) for r in rows)
    default_w = min(24, max(len(_plain(r.default)) for r in rows))
    head = f"  {'parameter':<{name_w}}  {'type':<{kind_w}}  {'default':<{default_w}}  meaning"
    indent = 2 + name_w + 2 + kind_w + 2 + default_w + 2
    lines = [f"usage: {prog} [-h] [--ros-args [-p NAME:=VALUE]... [--params-file FILE] [-r FROM:=TO]...]", ""]
    lines += textwrap.wrap(summary, width) + [""]
    lines += textwrap.wrap(f"Parameters (-p NAME:=VALUE, or under '{node_name}: ros__parameters:' in a params "
                           "file; an unknown name is refused):", width)
    lines += ["", head]
    for r in rows:
        prefix = f"  {r.name:<{name_w}}  {r.kind:<{kind_w}}  {_plain(r.default):<{default_w}}  "
        body = textwrap.wrap(r.meaning, max(30, width - indent)) or [""]
        lines.append(prefix + body[0])
        lines += [" " * indent + b for b in body[1:]]
    if epilog:
        lines += [""] + [ln for para in epilog.split("\n") for ln in (textwrap.wrap(para, width) or [""])]
    return "\n".join(lines) + "\n"


def _read_params_file(path: str) -> Any:
    import yaml
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise ArgumentError(f"--params-file {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ArgumentError(f"--params-file {path}: not a text file ({exc.reason})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ArgumentError(f"--params-file {path}: not valid YAML: {where}{problem}") from None


def params_file_content(path: str) -> dict[str, dict[str, Any]]:
    """``{node key: {parameter: value}}`` of a params file; ArgumentError (one line) otherwise."""
    data = _read_params_file(path)
    if not isinstance(data, dict) or not data:
        raise ArgumentError(f"--params-file {path}: expected 'node_name: ros__parameters: {{...}}' blocks, got "
                            f"{type(data).__name__ if data is not None else 'an empty file'}")
    out: dict[str, dict[str, Any]] = {}
    for node, block in data.items():
        if not isinstance(block, dict) or "ros__parameters" not in block:
            raise ArgumentError(f"--params-file {path}: block {node!r} has no 'ros__parameters:' mapping")
        params = block["ros__parameters"]
        if not isinstance(params, dict):
            raise ArgumentError(f"--params-file {path}: {node}: ros__parameters must be a mapping of "
                                "name: value")
        out[str(node)] = {str(k): v for k, v in params.items()}
    return out


def check_ros_args(ros: Sequence[str]) -> list[str]:
    """Raise ArgumentError for a malformed ROS argument rcl would refuse with a cryptic line;
    returns the params files named."""
    files: list[str] = []
    i = 0
    while i < len(ros):
        flag = ros[i]
        if flag in VALUE_FLAGS:
            if i + 1 >= len(ros):
                raise ArgumentError(f"{flag} at the end of the ROS arguments: it needs a value")
            value = ros[i + 1]
            if flag in ("-p", "--param"):
                name = value.split(":=", 1)[0]
                if ":=" not in value or not name.split(":")[-1].strip():
                    raise ArgumentError(f"{flag} {value}: expected NAME:=VALUE (e.g. -p max_iterations:=5)")
            elif flag in ("-r", "--remap") and ":=" not in value:
                raise ArgumentError(f"{flag} {value}: expected FROM:=TO (e.g. -r __ns:=/rig_a)")
            elif flag == "--params-file":
                params_file_content(value)
                files.append(value)
            i += 2
            continue
        i += 1
    return files


def node_name_of(ros: Sequence[str], default: str) -> tuple[str, str]:
    """(namespace, node name) after the ``__ns``/``__node`` remaps of the ROS arguments."""
    ns, name = "/", default
    for flag, value in zip(ros, list(ros[1:]) + [""]):
        if flag not in ("-r", "--remap") or ":=" not in value:
            continue
        lhs, rhs = value.split(":=", 1)
        target = lhs.split(":")
        if len(target) == 2 and target[0] not in (default, name):
            continue                                  # a rule for another node
        if target[-1] == "__ns":
            ns = rhs if rhs.startswith("/") else "/" + rhs
        elif target[-1] == "__node":
            name = rhs
    return ns.rstrip("/") or "/", name


def _matches(key: str, fqn: str) -> bool:
    """Whether a params-file node key (``name``, ``/ns/name``, ``/**``, ``*`` tokens) names ``fqn``."""
    key = key if key.startswith("/") else "/" + key
    want, have = key.strip("/").split("/"), fqn.strip("/").split("/")

    def match(k: list[str], h: list[str]) -> bool:
        if not k:
            return not h
        if k[0] == "**":
            return any(match(k[1:], h[i:]) for i in range(len(h) + 1))
        return bool(h) and (k[0] == "*" or k[0] == h[0]) and match(k[1:], h[1:])
    return match(want, have)


def params_file_blocks(files: Sequence[str], namespace: str, name: str) -> list[str]:
    """Check every params file has a block for this node; returns warnings for blocks of other nodes.

    ArgumentError when a file holds no block that applies to ``namespace``/``name`` (its
    parameters would all be ignored): the message names the blocks it has and the closest.
    """
    fqn = (namespace.rstrip("/") + "/" + name) if namespace != "/" else "/" + name
    warnings: list[str] = []
    for path in files:
        blocks = params_file_content(path)
        ours = [k for k in blocks if _matches(k, fqn)]
        others = [k for k in blocks if k not in ours]
        if not ours:
            near = closest(name, [k.strip("/").split("/")[-1] for k in others])
            raise ArgumentError(f"--params-file {path}: no block for node {fqn} (it has "
                                f"{', '.join(repr(k) for k in others)}"
                                + (f"; is {near!r} meant to be {name!r}?" if near and near != name else "") + ")")
        for k in others:
            if k.strip("/").split("/")[-1] not in SUITE_NODES:
                near = closest(k.strip("/").split("/")[-1], [name])
                warnings.append(f"--params-file {path}: block {k!r} is not for node {fqn}: ignored"
                                + (f" (is it meant to be {name!r}?)" if near else ""))
    return warnings


def unknown_overrides(node: Any, declared: Iterable[str]) -> list[tuple[str, str]]:
    """(name, closest declared name) of every value given to ``node`` it does not declare.

    The overrides are rclpy's own merge of the command line's ``-p`` and the params files'
    blocks that apply to the node (``Node._parameter_overrides``), plus ``parameter_overrides``.
    """
    known = set(declared) | set(RCLPY_PARAMETERS)
    given = getattr(node, "_parameter_overrides", {}) or {}
    return [(n, closest(n, known - set(RCLPY_PARAMETERS))) for n in sorted(given) if n not in known]


def init(args: Sequence[str], **kwargs: Any) -> Optional[str]:
    """``rclpy.init(args=args, **kwargs)``; the one line saying why rcl refused the arguments, or None.

    rcl logs its own "Failed to parse global arguments" line on stderr before it raises; that
    line is silenced (descriptor 2 points at /dev/null for the call), the reason is returned.
    """
    import rclpy
    saved = _silence_stderr()
    try:
        rclpy.init(args=list(args), **kwargs)
        return None
    except Exception as exc:   # RCLError, UnknownROSArgsError: a bad command line
        return _one_line(exc)
    finally:
        _restore_stderr(saved)


def _silence_stderr() -> Optional[int]:
    try:
        saved = os.dup(2)
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 2)
        os.close(null)
        return saved
    except OSError:
        return None


def _restore_stderr(saved: Optional[int]) -> None:
    if saved is not None:
        os.dup2(saved, 2)
        os.close(saved)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if type(exc).__name__ == "UnknownROSArgsError":
        return f"unknown ROS argument(s) {text}"
    text = text.removeprefix("failed to initialize rcl: ")
    cut = text.find(", at /")
    return (text[:cut] if cut > 0 else text).rstrip(". ") or type(exc).__name__
