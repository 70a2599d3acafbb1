"""A drive set: the road events of a durability schedule, each iterated to its own sign-off on one
identification of the rig. ROS-free: the schedule (:func:`read_schedule`) and the set's summary
(:func:`set_summary`) from the targets' own summaries.

A schedule names the target files and, per target, optionally its name, tolerance and sign-off
bands, whether it is band-limited to the control band, the sample rate of a CSV without a time
column, and its place in the order (docs/driveset.md):

* a YAML file (``.yaml``/``.yml``): ``targets:``, a list of mappings with the keys of :data:`KEYS`;
* a CSV file (``.csv``) whose header names those keys (``file`` required; a CSV without a ``file``
  column is a target), one row per target; list values (the sign-off bands, per-channel
  tolerances) are numbers separated by spaces; ``#`` starts a comment line;
* target files separated by commas (every target with the set's parameters), or one target file.

Files are relative to the schedule's directory. Targets are iterated in the order of their
``order`` values, or as listed when none has one. Any problem is an :class:`InputError` naming the
schedule, the target and the key.
"""
from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Optional, Sequence

from .records import InputError

#: the keys a target of a schedule may give, and the iterate parameter each sets
KEYS = ("name", "file", "order", "tolerance_pct", "channel_tolerance_pct", "damage_ratio_band", "peak_ratio_band",
        "sample_rate", "target_band_filter")
#: keys whose value is a list of numbers
LIST_KEYS = ("channel_tolerance_pct", "damage_ratio_band", "peak_ratio_band")
#: keys that are iterate parameters of the target's campaign
PARAMETER_KEYS = ("tolerance_pct", "channel_tolerance_pct", "damage_ratio_band", "peak_ratio_band", "sample_rate",
                  "target_band_filter")
#: keys whose value is true or false
BOOL_KEYS = ("target_band_filter",)
#: a drive set's run directory holds this manifest (its parameters, schedule and targets as it started)
SET_FILE = "set.json"
#: ``drive_set:=example``: the shipped set's schedule (package ``ilc_drivefile.data``)
EXAMPLE = "example"
EXAMPLE_SCHEDULE = ("example_set", "schedule.yaml")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


@dataclass(frozen=True)
class SetTarget:
    """One target of a drive set."""

    name: str
    file: str                                     # the path as it is opened (relative to the schedule resolved)
    overrides: dict[str, Any] = field(default_factory=dict)   # iterate parameters this target sets
    order: Optional[int] = None

    def folder(self, index: int) -> str:
        """Its folder in the set's run directory: ``NN_name`` (``index`` counts from 1)."""
        return f"{index:02d}_{self.name}"

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "file": self.file, "overrides": dict(self.overrides), "order": self.order}


@dataclass(frozen=True)
class DriveSet:
    """The targets of a set, in the order they are iterated, and where the schedule came from."""

    source: str
    targets: tuple[SetTarget, ...]


def example_schedule() -> Path:
    """The shipped example set's schedule file."""
    ref = resources.files("ilc_drivefile.data").joinpath(*EXAMPLE_SCHEDULE)
    return Path(str(ref))


def read_schedule(spec: str) -> DriveSet:
    """The drive set ``spec`` names: ``example``, a ``.yaml``/``.yml``/``.csv`` schedule, or files
    separated by commas. InputError (one line) for anything that is not a valid set."""
    spec = str(spec).strip()
    if spec == EXAMPLE:
        spec = str(example_schedule())
    suffix = Path(spec).suffix.lower()
    if "," not in spec and (suffix in (".yaml", ".yml") or (suffix == ".csv" and _is_csv_schedule(Path(spec)))):
        path = Path(spec)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise InputError(spec, "drive_set", f"cannot read the schedule: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise InputError(spec, "drive_set", "the schedule is not UTF-8 text") from None
        rows = _yaml_rows(text, spec) if suffix != ".csv" else _csv_rows(text, spec)
        return _drive_set(rows, spec, path.parent)
    files = [f.strip() for f in spec.split(",") if f.strip()]
    return _drive_set([{"file": f} for f in files], "drive_set", Path("."))


def _is_csv_schedule(path: Path) -> bool:
    """Whether a ``.csv`` file is a schedule (its header has a ``file`` column), not a CSV target."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.strip() and not line.lstrip().startswith("#"):
                    return "file" in [c.strip() for c in line.strip().split(",")]
    except OSError:
        return True          # reading it as a schedule says why it cannot be read
    return True


def _yaml_rows(text: str, source: str) -> list[dict[str, Any]]:
    import yaml
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "yaml"
        raise InputError(source, where, f"not valid YAML: {getattr(exc, 'problem', None) or exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("targets"), list):
        raise InputError(source, "targets", "expected a mapping with 'targets:', a list of targets")
    unknown = sorted(set(doc) - {"targets"})
    if unknown:
        raise InputError(source, unknown[0], "unknown key (a schedule has 'targets:' only)")
    rows = []
    for i, item in enumerate(doc["targets"], 1):
        if isinstance(item, str):
            item = {"file": item}
        if not isinstance(item, dict):
            raise InputError(source, f"target {i}", f"expected a mapping or a file name, got {item!r}")
        rows.append(dict(item))
    return rows


def _csv_rows(text: str, source: str) -> list[dict[str, Any]]:
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError(source, "header", "no header line (expected columns such as name,file,tolerance_pct)")
    reader = csv.DictReader(io.StringIO("\n".join(lines)))
    header = [h.strip() for h in (reader.fieldnames or [])]
    if "file" not in header:
        raise InputError(source, "header", f"no 'file' column (columns: {', '.join(header)})")
    rows = []
    for i, raw in enumerate(reader, 1):
        if None in raw:
            raise InputError(source, f"target {i}", "more fields than the header has columns")
        row: dict[str, Any] = {}
        for key, value in raw.items():
            value = (value or "").strip()
            if not value:
                continue
            k = key.strip()
            row[k] = value.split() if k in LIST_KEYS else value
        rows.append(row)
    return rows


def _number(source: str, where: str, value: Any, integer: bool = False) -> Any:
    try:
        if isinstance(value, bool):
            raise ValueError
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(source, where, f"must be a number, got {value!r}") from None
    if integer:
        if not x.is_integer():
            raise InputError(source, where, f"must be an integer, got {value!r}")
        return int(x)
    return x


def _bool(source: str, where: str, value: Any) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("true", "yes", "1"):
        return True
    if text in ("false", "no", "0"):
        return False
    raise InputError(source, where, f"must be true or false, got {value!r}")


def _target(row: dict[str, Any], i: int, source: str, base: Path) -> SetTarget:
    where = f"target {i}"
    unknown = sorted(set(row) - set(KEYS))
    if unknown:
        raise InputError(source, f"{where}: {unknown[0]}", f"unknown key (known: {', '.join(KEYS)})")
    file = str(row.get("file") or "").strip()
    if not file:
        raise InputError(source, f"{where}: file", "missing: every target names its file")
    path = Path(file) if Path(file).is_absolute() else base / file
    name = str(row.get("name") or Path(file).stem).strip()
    if not _NAME.match(name):
        raise InputError(source, f"{where}: name", f"{name!r}: letters, digits, '_', '.', '-' only (at most 64), "
                         "not starting with a separator")
    overrides: dict[str, Any] = {}
    for key in PARAMETER_KEYS:
        if key not in row or row[key] is None:
            continue
        value = row[key]
        if key in BOOL_KEYS:
            overrides[key] = _bool(source, f"{where}: {key}", value)
        elif key in LIST_KEYS:
            if not isinstance(value, (list, tuple)):
                raise InputError(source, f"{where}: {key}", f"must be a list of numbers, got {value!r}")
            overrides[key] = [_number(source, f"{where}: {key}", v) for v in value]
        else:
            overrides[key] = _number(source, f"{where}: {key}", value)
    order = _number(source, f"{where}: order", row["order"], integer=True) if row.get("order") is not None else None
    return SetTarget(name=name, file=str(path), overrides=overrides, order=order)


def _drive_set(rows: Sequence[dict[str, Any]], source: str, base: Path) -> DriveSet:
    if not rows:
        raise InputError(source, "targets", "no targets: a drive set names at least one target file")
    targets = [_target(r, i, source, base) for i, r in enumerate(rows, 1)]
    names = [t.name for t in targets]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise InputError(source, f"name {twice[0]}", "two targets have this name (give each its own 'name')")
    ordered = [t.order is not None for t in targets]
    if any(ordered) and not all(ordered):
        raise InputError(source, "order", "some targets give an order and some do not: give every target one, "
                         "or none (then they run as listed)")
    if all(ordered):
        orders = [t.order for t in targets]
        dup = sorted({o for o in orders if orders.count(o) > 1})
        if dup:
            raise InputError(source, f"order {dup[0]}", "two targets have this order")
        targets.sort(key=lambda t: t.order)
    return DriveSet(source=source, targets=tuple(targets))


# -- the set's summary ------------------------------------------------------------------------
def _worst(s: dict[str, Any]) -> tuple[Optional[str], Optional[float]]:
    its = s.get("iterations") or []
    if not its:
        return None, None
    errs = its[-1].get("rms_error_pct") or []
    names = s.get("channel_names") or []
    vals = [(v, n) for v, n in zip(errs, names) if v is not None]
    if not vals:
        return None, None
    v, n = max(vals)
    return n, v


def target_row(target: SetTarget, index: int, summary: Optional[dict[str, Any]], record_s: float,
               identification_s: float) -> dict[str, Any]:
    """One target's line of the set summary, from its own summary.json (None: not run yet).

    Rig time: every playout's length as the rig plays it in real time (the played record, or the
    identification noise), summed."""
    row: dict[str, Any] = {"index": index, "name": target.name, "folder": target.folder(index), "file": target.file}
    if summary is None:
        return {**row, "status": "not run", "converged": False}
    pl = summary.get("playouts") or {}
    worst, err = _worst(summary)
    held = ((summary.get("signoff") or {}).get("held") or {}).get("held")
    failure = summary.get("failure")
    status = ("converged" if summary.get("converged") else "not converged") if not failure else \
        ("stopped" if failure.get("kind") == "stopped" else "failed")
    ident = int(pl.get("identification", 0))
    return {**row, "status": status, "converged": bool(summary.get("converged")),
            "converged_at_iteration": summary.get("converged_at_iteration"),
            "last_k": (summary.get("iterations") or [{}])[-1].get("k"), "playouts": int(pl.get("total", 0)),
            "identification": ident, "worst_channel": worst, "worst_rms_error_pct": err, "signoff_held": held,
            "rig_time_s": int(pl.get("total", 0)) * record_s + ident * identification_s,
            "stop_reason": summary.get("stop_reason")}


def set_summary(rows: Sequence[dict[str, Any]], *, schedule: str, rig: str, parameters: dict[str, Any],
                stop_reason: str = "") -> dict[str, Any]:
    """The set's summary.json (before its ``outputs``): per target its row, and the totals; the stop
    reason when not given: ``converged`` (every target), else how many converged."""
    ran = [r for r in rows if r["status"] != "not run"]
    totals = {"targets": len(rows), "converged": sum(1 for r in rows if r["converged"]),
              "playouts": sum(r.get("playouts", 0) for r in ran),
              "identification": sum(r.get("identification", 0) for r in ran),
              "rig_time_s": sum(r.get("rig_time_s", 0.0) for r in ran)}
    totals["playouts_with_identification"] = totals["playouts"] + totals["identification"]
    converged = totals["converged"] == len(rows)
    if not stop_reason:
        stop_reason = "converged" if converged else f"{totals['converged']} of {len(rows)} targets converged"
    return {"kind": "drive_set", "schedule": schedule, "rig": rig, "converged": converged,
            "failed": any(r["status"] == "failed" for r in rows), "stop_reason": stop_reason,
            "targets": list(rows), "totals": totals, "parameters": parameters}
