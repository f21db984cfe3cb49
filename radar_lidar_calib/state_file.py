"""The calibration state file: the estimate, its statistics and every measurement, in YAML.

Written atomically (a temporary file in the same folder, fsync, rename), so a reader -- or a
restart after SIGKILL -- sees the previous file or the whole new one, never half of one. It also
holds the accepted calibration (``state.accepted``, the node's, :mod:`.publication`) and its
``static_transform_publisher`` command. Read back by :func:`read_state`, restored by :func:`restore`.

The measurements are one block of comma-separated rows under ``measurements``, the columns named
by ``measurement_columns``: written by one format operation per 4096 rows and read by numpy, so a
day of 4 Hz pairs saves in about a second, where YAML lists of Python numbers (version 1, still
read) took seconds per 20 000 rows and a Python object per number. Version 3 added each pair's
twist and compensated time offset; files of versions 1 and 2 read without them (0: no time-offset term).
Version 5 added the closed segments (:mod:`.segments`); files of version 4 read as one segment.
"""
from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import yaml

from .config import write_text_atomic
from .errors import ConfigError
from .statistics import padded_table, TABLE_COLUMNS

VERSION = 5
_ACCEPTED = TABLE_COLUMNS.index("accepted")
_ROW = ",".join(["%d" if k == _ACCEPTED else "%r" for k in range(len(TABLE_COLUMNS))]) + "\n"  # repr: exact
_ROWS_PER_FORMAT = 4096
#: the blocks of rows a state file holds: the statistics' measurements, the bootstrap's (while it runs)
#: and the closed segments' (one after another, ``state.segments[i].rows`` each)
TABLES = ("measurements", "bootstrap_measurements", "segment_measurements")


# libyaml when PyYAML has it (faster than the pure-Python one), same text; the measurements bypass it
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _clean(value):
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_clean(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def measurement_text(table: np.ndarray, indent: str = "  ") -> str:
    """The rows of ``table`` ((n, 13), :data:`~.statistics.TABLE_COLUMNS`) as comma-separated lines,
    each float exact (its repr), ``accepted`` as 0 / 1."""
    table = np.asarray(table, float).reshape(-1, len(TABLE_COLUMNS))
    row = indent + _ROW
    return "".join((row * len(block)) % tuple(block.ravel().tolist())
                   for block in (table[k: k + _ROWS_PER_FORMAT] for k in range(0, len(table), _ROWS_PER_FORMAT)))


def write_state(path: str | Path, result: dict, state: dict) -> Path:
    """Write the state (``Calibrator.result()`` without its pair list, plus ``Calibrator.state()``,
    whose ``measurements`` is the (n, 13) table)."""
    from .exports import static_transform_publisher

    summary = {k: v for k, v in result.items() if k != "pairs"}
    cmd, accepted = None, state.get("accepted")
    if accepted:  # the accepted calibration, whole
        cmd = static_transform_publisher(result["parent_frame"], result["child_frame"],
                                         [accepted[k] for k in ("x", "y", "z", "roll", "pitch", "yaw")])
    elif all(result.get(k) is not None and math.isfinite(result[k]) for k in ("x", "y", "yaw")):
        cmd = static_transform_publisher(result["parent_frame"], result["child_frame"],
                                         [result["x"], result["y"], 0.0, 0.0, 0.0, result["yaw"]])
    rest = {k: v for k, v in state.items() if k not in TABLES}
    doc = {"version": VERSION, "T_lidar_radar": _clean(summary), "static_transform_publisher": cmd,
           "state": _clean(rest), "measurement_columns": list(TABLE_COLUMNS)}
    empty = np.zeros((0, len(TABLE_COLUMNS)))
    text = ("# radar_lidar_calib calibration state (written atomically; restored at start)\n"
            + yaml.dump(doc, Dumper=_DUMPER, sort_keys=False, default_flow_style=None, width=10_000)
            + "".join(f"{key}: |\n" + measurement_text(state.get(key, empty)) for key in TABLES))
    write_text_atomic(path, text)
    return Path(path)


def _measurement_table(doc: dict, key: str = "measurements") -> np.ndarray:
    """The (n, 13) rows of block ``key`` of a state file of any version (version 1: measurements only)."""
    if doc.get("version") == 1:  # YAML lists: stamp, x, y, yaw, score[, accepted]
        rows = doc["state"].get(key, [])
        if not isinstance(rows, list):
            raise ValueError(f"measurements {type(rows).__name__}")
        for row in rows:
            if not isinstance(row, list) or len(row) not in (5, 6) or len(row) != len(rows[0]):
                raise ValueError(f"measurement {row!r}")
        return padded_table(np.array([[np.nan if v is None else float(v) for v in row] for row in rows], float).reshape(
            -1, len(rows[0]) if rows else 6))
    columns = {2: TABLE_COLUMNS[:6], 3: TABLE_COLUMNS[:10], 4: TABLE_COLUMNS, VERSION: TABLE_COLUMNS}.get(doc.get("version"))
    if columns is None:
        raise ValueError(f"version {doc.get('version')!r}")
    if tuple(doc.get("measurement_columns", ())) != columns:
        raise ValueError(f"measurement_columns {doc.get('measurement_columns')!r}, not {list(columns)}")
    return _rows(doc.get(key) or "", columns, key)


def _rows(text, columns: tuple, key: str) -> np.ndarray:
    if not isinstance(text, str):
        raise ValueError(f"{key} {type(text).__name__}, not comma-separated rows")
    if not text.strip():
        return np.zeros((0, len(TABLE_COLUMNS)))
    table = np.loadtxt(io.StringIO(text), delimiter=",", ndmin=2, dtype=float)
    if table.shape[1] != len(columns):
        raise ValueError(f"{key} with {table.shape[1]} columns, not {len(columns)}")
    return table if len(columns) == len(TABLE_COLUMNS) else padded_table(table)


def move_aside(path: str | Path) -> Path:
    """Rename a state file that cannot be used to ``<name>.unreadable-<UTC time>`` beside it (nothing
    is deleted); returns the new path."""
    from datetime import datetime, timezone

    path = Path(path)
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
    target = path.with_name(f"{path.name}.unreadable-{stamp}")
    path.rename(target)
    return target


def read_state(path: str | Path) -> dict | None:
    """The saved ``Calibrator.state()`` (None when the file does not exist), its ``measurements``
    an (n, 13) array of :data:`~.statistics.TABLE_COLUMNS`; a file that is not a state file is a
    :class:`~.errors.ConfigError` naming it."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        doc = yaml.load(path.read_text(), Loader=_LOADER)
        state = dict(doc["state"])
        for key in TABLES:
            state[key] = _measurement_table(doc, key)
        return state
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError, ValueError) as exc:
        raise ConfigError(f"{path}: not a radar_lidar_calib state file ({type(exc).__name__}: {exc})") from exc


def restore(cal, path: str | Path, strict: bool = False):
    """``cal`` (a :class:`~.pipeline.Calibrator`) restored from the state file ``path``: (the state
    restored, None when there is no file; where an unusable file was moved aside; the line that says
    why, ''). A file that cannot be read, is of another configuration (frames, BEV grid, translator)
    or cannot be restored is moved aside (``strict``: a :class:`~.errors.ConfigError`), and ``cal`` is
    then left as it was given (fresh)."""
    try:
        state = read_state(path)
        if state is None:
            return None, None, ""
        saved, mine = state.get("configuration") or {}, cal.configuration()
        differ = [f"{k} {saved[k]!r} (this node: {mine[k]!r})" for k in mine if k in saved and saved[k] != mine[k]]
        if differ:
            raise ConfigError(f"{path}: a state file of another configuration: {', '.join(differ)}")
        cal.restore(state)
        return state, None, ""
    except Exception as exc:  # noqa: BLE001 -- unreadable, foreign, or not restorable: never the caller's end
        cause = exc if isinstance(exc, ConfigError) else ConfigError(
            f"{path}: cannot be restored ({type(exc).__name__}: {exc})")
        if strict:
            raise cause from exc
        try:
            moved = move_aside(path)
        except OSError as err:  # e.g. a read-only folder: the file stays, and is not written over
            return None, None, f"{cause}; it cannot be moved aside ({err}): starting fresh, without a state file"
        return None, moved, f"{cause}; moved aside to {moved}; starting fresh"
