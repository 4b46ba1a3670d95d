"""Driving logs in the ``nlk-log/1`` format: read, validate, write, stream.

The format is defined in ``log-format.md`` (the contract between every writer and every
reader of driving logs). A log is a CSV (UTF-8, comma separated, one header row; also
gzip-compressed as ``.csv.gz``) or an Apache Parquet file, with an optional sidecar
``NAME.meta.json`` beside it.

Every fault in a file is refused with a :class:`LogFormatError` whose message is one line::

    FILE: column 'COL' row R (line L): what is wrong; how to fix

``row`` is the 1-based *data* row (the first sample after the header is row 1); for CSV
files ``line`` is the 1-based physical line of the file (the header is line 1). Faults of
the whole file leave out the column or row.

Rules checked by :func:`read_log` (and by :func:`write_log` before anything is written):

- the file exists, is readable, is not empty, and is a CSV text or a Parquet file as its
  suffix says (``.csv``, ``.csv.gz``, ``.parquet``);
- the header has every required column, no duplicate or empty names;
- every value of the required and known optional columns is a finite number (no text,
  no empty cell, no NaN, no infinity); Parquet columns have a numeric type;
- ``time_s`` strictly increases, spans at least 2 s (last minus first), and is sampled at
  a uniform rate between 10 Hz and 1 kHz. *Uniform* means every time step is within 1 %
  of the median time step;
- ``lane_index`` holds integers >= 0, ``lane_width_m`` is > 0;
- the sidecar, if present, is a JSON object; ``format`` if present is ``"nlk-log/1"``;
  ``speed_class_mph`` is a number, ``lane_width_m`` a positive number, ``vehicle`` an
  object of numbers (``steering_ratio`` > 0), ``source`` is ``"recorded"`` or
  ``"synthetic"``, ``driver`` and ``notes`` are strings. Other keys are kept unchecked.

Columns that the page does not list are allowed and kept. Importing this module has no
side effects; pyarrow is imported only when a Parquet file is read or written or a CSV
file is written.
"""

from __future__ import annotations

import codecs
import csv
import gzip
import io
import json
import math
import os
import re
import signal
import socket
import threading
import time as _time
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np
import pandas as pd

from nlk.plugin.errors import NLKError

__all__ = [
    "FORMAT",
    "REQUIRED_COLUMNS",
    "OPTIONAL_COLUMNS",
    "DEFAULT_LANE_WIDTH_M",
    "MIN_DURATION_S",
    "MIN_RATE_HZ",
    "MAX_RATE_HZ",
    "RATE_TOLERANCE",
    "LogFormatError",
    "Log",
    "read_log",
    "write_log",
    "LogWriter",
    "read_sidecar",
    "sidecar_path",
]

#: Format tag written into (and accepted from) the sidecar's ``format`` key.
FORMAT = "nlk-log/1"

#: Required columns, in the order of the format page (and of written files).
REQUIRED_COLUMNS: tuple[str, ...] = (
    "time_s",
    "x_m",
    "y_m",
    "x_ref_m",
    "y_ref_m",
    "yaw_rad",
    "speed_mps",
    "steering_wheel_deg",
)

#: Optional columns known to the format, in the order of the format page.
OPTIONAL_COLUMNS: tuple[str, ...] = (
    "yaw_rate_radps",
    "relative_yaw_rad",
    "steering_torque_nm",
    "lane_width_m",
    "lane_index",
)

#: Lane width assumed when neither the column nor the sidecar gives one, m.
DEFAULT_LANE_WIDTH_M = 4.0
#: Shortest accepted log (last time minus first time), s.
MIN_DURATION_S = 2.0
#: Slowest accepted sample rate, Hz.
MIN_RATE_HZ = 10.0
#: Fastest accepted sample rate, Hz.
MAX_RATE_HZ = 1000.0
#: Largest accepted relative deviation of one time step from the median time step.
RATE_TOLERANCE = 0.01

_KNOWN = REQUIRED_COLUMNS + OPTIONAL_COLUMNS
_SUFFIXES = (".csv.gz", ".csv", ".parquet")
_SOURCES = ("recorded", "synthetic")
_SNIFF_BYTES = 65536
# a number as the CSV reader accepts it (surrounding blanks allowed)
_NUMBER_RE = r"\s*[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?\s*"
_NONFINITE_WORDS = {"nan", "+nan", "-nan", "inf", "+inf", "-inf", "infinity", "+infinity",
                    "-infinity", "na", "n/a", "null", "none", "#n/a", "<na>"}


class LogFormatError(NLKError, ValueError):
    """A driving log, its sidecar, or data to be written breaks the ``nlk-log/1`` format.

    The message is one line: the file, the column and/or row, what is wrong and, where
    sensible, how to fix it.
    """


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------

def _one_line(text: object, limit: int = 200) -> str:
    s = " ".join(str(text).split())
    return s if len(s) <= limit else s[: limit - 3] + "..."


def _num(v: float) -> str:
    """Short text of a number for messages."""
    if isinstance(v, (float, np.floating)) and math.isnan(v):
        return "NaN"
    return f"{float(v):.10g}"


def _suffix_of(path: Path) -> str | None:
    name = path.name.lower()
    for suf in _SUFFIXES:
        if name.endswith(suf) and len(name) > len(suf):
            return suf
    return None


def _check_suffix(path: Path) -> str:
    suf = _suffix_of(path)
    if suf is None:
        raise LogFormatError(
            f"{path.name}: unknown file type {''.join(path.suffixes) or '(no suffix)'!s}; "
            "a driving log must be named *.csv, *.csv.gz or *.parquet")
    return suf


def sidecar_path(path: str | os.PathLike) -> Path:
    """Return the sidecar path ``NAME.meta.json`` of a log file.

    Parameters
    ----------
    path : str or path-like
        The log file ``NAME.csv``, ``NAME.csv.gz`` or ``NAME.parquet`` (a path that
        already ends with ``.meta.json`` is returned unchanged).

    Returns
    -------
    pathlib.Path
        ``NAME.meta.json`` in the same folder.
    """
    p = Path(path)
    if p.name.lower().endswith(".meta.json"):
        return p
    suf = _suffix_of(p)
    stem = p.name[: -len(suf)] if suf else p.stem
    return p.with_name(stem + ".meta.json")


def _is_number(v: object) -> bool:
    return (isinstance(v, (int, float)) and not isinstance(v, bool)
            and math.isfinite(float(v)))


def _check_meta(meta: object, where: str) -> dict:
    """Type-check sidecar metadata; return a shallow copy. ``where`` names the file."""
    if not isinstance(meta, Mapping):
        raise LogFormatError(
            f"{where}: metadata must be a JSON object {{...}}, not {type(meta).__name__}")
    meta = dict(meta)
    for k in meta:
        if not isinstance(k, str):
            raise LogFormatError(f"{where}: metadata key {k!r} is not a string")
    if "format" in meta and meta["format"] != FORMAT:
        raise LogFormatError(
            f"{where}: key 'format' is {meta['format']!r}, expected {FORMAT!r}; "
            "this reader knows only nlk-log/1")
    if "speed_class_mph" in meta and not _is_number(meta["speed_class_mph"]):
        raise LogFormatError(
            f"{where}: key 'speed_class_mph' must be a number, got {meta['speed_class_mph']!r}")
    if "lane_width_m" in meta:
        v = meta["lane_width_m"]
        if not _is_number(v) or v <= 0:
            raise LogFormatError(
                f"{where}: key 'lane_width_m' must be a positive number of metres, got {v!r}")
    if "vehicle" in meta:
        veh = meta["vehicle"]
        if not isinstance(veh, Mapping):
            raise LogFormatError(
                f"{where}: key 'vehicle' must be an object of numbers, got {veh!r}")
        for k, v in veh.items():
            if not _is_number(v):
                raise LogFormatError(
                    f"{where}: key 'vehicle.{k}' must be a finite number, got {v!r}")
        if "steering_ratio" in veh and veh["steering_ratio"] <= 0:
            raise LogFormatError(
                f"{where}: key 'vehicle.steering_ratio' must be > 0, "
                f"got {veh['steering_ratio']!r}")
    if "source" in meta and meta["source"] not in _SOURCES:
        raise LogFormatError(
            f"{where}: key 'source' is {meta['source']!r}, expected 'recorded' or 'synthetic'")
    for k in ("driver", "notes"):
        if k in meta and not isinstance(meta[k], str):
            raise LogFormatError(f"{where}: key {k!r} must be a string, got {meta[k]!r}")
    return meta


def read_sidecar(path: str | os.PathLike) -> dict:
    """Read and check the sidecar metadata of a log.

    Parameters
    ----------
    path : str or path-like
        The log file (its sidecar ``NAME.meta.json`` is read) or the sidecar itself.

    Returns
    -------
    dict
        The metadata (a new dict); ``{}`` when there is no sidecar. Unknown keys are kept.

    Raises
    ------
    LogFormatError
        The sidecar is not valid UTF-8 JSON, not an object, or a known key has a wrong
        type or value.
    """
    sp = sidecar_path(path)
    try:
        raw = sp.read_bytes()
    except FileNotFoundError:
        return {}
    except IsADirectoryError:
        raise LogFormatError(f"{sp.name}: is a folder, not a JSON file") from None
    except OSError as e:
        raise LogFormatError(f"{sp.name}: cannot read: {_one_line(e.strerror or e)}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise LogFormatError(f"{sp.name}: not UTF-8 text (byte offset {e.start})") from None
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as e:
        raise LogFormatError(
            f"{sp.name}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    except RecursionError:
        raise LogFormatError(f"{sp.name}: invalid JSON (nested too deeply)") from None
    return _check_meta(meta, sp.name)


class _Ctx:
    """Where a fault is: file name and a function mapping data rows to file lines."""

    def __init__(self, name: str, line_of: Callable[[int], int | None] | None = None):
        self.name = name
        self.line_of = line_of

    def where(self, column: str | None = None, row0: int | None = None) -> str:
        parts = []
        if column is not None:
            parts.append(f"column '{column}'")
        if row0 is not None:
            s = f"row {row0 + 1}"
            line = self.line_of(row0) if self.line_of is not None else None
            if line is not None:
                s += f" (line {line})"
            parts.append(s)
        return " ".join(parts)

    def error(self, what: str, column: str | None = None, row0: int | None = None
              ) -> LogFormatError:
        w = self.where(column, row0)
        return LogFormatError(f"{self.name}: {w + ': ' if w else ''}{what}")


def _check_names(ctx: _Ctx, names: list) -> None:
    seen: dict[str, int] = {}
    for i, n in enumerate(names):
        if not isinstance(n, str):
            raise ctx.error(f"column name {n!r} (column {i + 1}) is not text")
        if n.strip() == "":
            raise ctx.error(f"column {i + 1} of the header has no name; name it or remove it "
                            "(a trailing comma or a saved table index makes one)")
        if n in seen:
            raise ctx.error(f"column '{n}' appears twice (columns {seen[n] + 1} and {i + 1}); "
                            "give every column its own name")
        seen[n] = i
    missing = [c for c in REQUIRED_COLUMNS if c not in seen]
    if missing:
        hints = []
        for m in missing:
            for n in names:
                if n.strip().lower() == m and n != m:
                    hints.append(f"'{n}' should be '{m}'")
        listed = ", ".join(f"'{m}'" for m in missing)
        msg = f"missing required column{'s' if len(missing) > 1 else ''} {listed}"
        if hints:
            msg += " (" + "; ".join(hints) + ")"
        else:
            msg += "; the header must name all of " + ", ".join(REQUIRED_COLUMNS)
        raise ctx.error(msg)


def _check_finite(ctx: _Ctx, name: str, arr: np.ndarray) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.argmax(bad))
        raise ctx.error(f"value {_num(arr[i])} is not a finite number", name, i)


def _validate(ctx: _Ctx, cols: dict[str, np.ndarray], n: int) -> None:
    """Check the rules that need finite numbers (time, rate, lanes)."""
    if n == 0:
        raise ctx.error("no data rows (only a header); a log needs at least 2 s of samples")
    t = cols["time_s"]
    dt = np.diff(t)
    bad = dt <= 0
    if bad.any():
        i = int(np.argmax(bad))
        if dt[i] == 0:
            what = (f"time {_num(t[i + 1])} repeats the previous row's time; "
                    "time_s must strictly increase (remove the duplicate row)")
        else:
            what = (f"time goes back from {_num(t[i])} to {_num(t[i + 1])}; "
                    "time_s must strictly increase (sort the rows by time)")
        raise ctx.error(what, "time_s", i + 1)
    duration = float(t[-1] - t[0]) if n > 1 else 0.0
    if n < 2 or duration < MIN_DURATION_S - 1e-9:
        raise ctx.error(
            f"only {_num(duration)} s of samples ({n} row{'s' if n != 1 else ''}, time_s "
            f"{_num(t[0])} to {_num(t[-1])}); a log needs at least {MIN_DURATION_S:g} s")
    med = float(np.median(dt))
    rate = 1.0 / med
    if rate < MIN_RATE_HZ * (1 - 1e-9) or rate > MAX_RATE_HZ * (1 + 1e-9):
        side = "below" if rate < MIN_RATE_HZ else "above"
        raise ctx.error(
            f"sample rate {_num(rate)} Hz (median time step {_num(med)} s) is {side} the "
            f"accepted {MIN_RATE_HZ:g} Hz to {MAX_RATE_HZ:g} Hz; resample the log")
    off = np.abs(dt - med) > RATE_TOLERANCE * med
    if off.any():
        i = int(np.argmax(off))
        raise ctx.error(
            f"time step {_num(dt[i])} s differs from the median step {_num(med)} s by more "
            f"than {RATE_TOLERANCE:.0%}: the rate must be uniform (a gap or jitter in "
            "time_s); resample the log or split it at the gap", "time_s", i + 1)
    if "lane_index" in cols:
        li = cols["lane_index"]
        bad = (li != np.round(li)) | (li < 0)
        if bad.any():
            i = int(np.argmax(bad))
            kind = "is negative" if li[i] < 0 and li[i] == np.round(li[i]) else \
                "is not an integer"
            raise ctx.error(f"lane index {_num(li[i])} {kind}; lane_index counts lanes "
                            "0, 1, 2, ... from the rightmost", "lane_index", i)
    if "lane_width_m" in cols:
        lw = cols["lane_width_m"]
        bad = lw <= 0
        if bad.any():
            i = int(np.argmax(bad))
            raise ctx.error(f"lane width {_num(lw[i])} m is not positive", "lane_width_m", i)


# --------------------------------------------------------------------------------------
# the Log
# --------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Log:
    """One driving log: its samples and its sidecar metadata.

    Parameters
    ----------
    path : pathlib.Path or None
        The file the log was read from (``None`` for a log built in memory).
    data : pandas.DataFrame
        One row per sample. Required and known optional columns are float64
        (``lane_index`` is int64); other columns are kept as read. Column order:
        required, known optional present, others.
    meta : dict
        Sidecar metadata (``{}`` when there is no sidecar).

    Notes
    -----
    Instances compare by identity (``eq=False``): a DataFrame has no single truth value.
    """

    path: Path | None
    data: pd.DataFrame
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        """Number of samples."""
        return len(self.data)

    def column(self, name: str) -> np.ndarray:
        """Return one column as a numpy array.

        Parameters
        ----------
        name : str
            Column name, e.g. ``"yaw_rad"``.

        Returns
        -------
        numpy.ndarray
            The values, one per sample, in the unit of the column name.

        Raises
        ------
        LogFormatError
            The log has no such column.
        """
        if name not in self.data.columns:
            label = self.path.name if self.path is not None else "log"
            raise LogFormatError(
                f"{label}: column '{name}' is not in this log (it has "
                f"{', '.join(map(str, self.data.columns))})")
        return self.data[name].to_numpy()

    @property
    def time_s(self) -> np.ndarray:
        """Sample times, s."""
        return self.column("time_s")

    @property
    def rate_hz(self) -> float:
        """Sample rate from the median time step, Hz (NaN for fewer than 2 samples)."""
        t = self.data["time_s"].to_numpy(dtype=float)
        if len(t) < 2:
            return math.nan
        return float(1.0 / np.median(np.diff(t)))

    @property
    def duration_s(self) -> float:
        """Last sample time minus first sample time, s (0 for fewer than 2 samples)."""
        t = self.data["time_s"].to_numpy(dtype=float)
        return float(t[-1] - t[0]) if len(t) > 1 else 0.0

    @property
    def lane_width_m(self) -> np.ndarray:
        """Lane width per sample, m.

        From the ``lane_width_m`` column if present, else the sidecar's ``lane_width_m``,
        else :data:`DEFAULT_LANE_WIDTH_M` (4.0 m).
        """
        if "lane_width_m" in self.data.columns:
            return self.data["lane_width_m"].to_numpy(dtype=float)
        w = self.meta.get("lane_width_m", DEFAULT_LANE_WIDTH_M)
        return np.full(len(self.data), float(w))

    @property
    def steering_ratio(self) -> float | None:
        """Steering ratio from the sidecar's ``vehicle.steering_ratio`` (-), else None."""
        veh = self.meta.get("vehicle")
        if isinstance(veh, Mapping) and veh.get("steering_ratio") is not None:
            return float(veh["steering_ratio"])
        return None


def _order(names: Iterable[str]) -> list[str]:
    names = list(names)
    return ([c for c in REQUIRED_COLUMNS if c in names]
            + [c for c in OPTIONAL_COLUMNS if c in names]
            + [c for c in names if c not in _KNOWN])


# --------------------------------------------------------------------------------------
# reading CSV
# --------------------------------------------------------------------------------------

def _open_binary(path: Path, gz: bool):
    return gzip.open(path, "rb") if gz else open(path, "rb")


def _sniff_csv(path: Path, gz: bool) -> list[str]:
    """Check the file looks like UTF-8 comma-separated text; return the header names."""
    name = path.name
    with open(path, "rb") as f:
        head = f.read(_SNIFF_BYTES)
    if gz:
        if not head.startswith(b"\x1f\x8b"):
            raise LogFormatError(f"{name}: not a gzip file; a *.csv.gz log must be "
                                 "gzip-compressed CSV (or rename it to *.csv)")
        try:
            with gzip.open(path, "rb") as f:
                head = f.read(_SNIFF_BYTES)
        except (OSError, EOFError, gzip.BadGzipFile) as e:
            raise LogFormatError(f"{name}: broken gzip data: {_one_line(e)}") from None
        if not head:
            raise LogFormatError(f"{name}: file is empty (no header, no data)")
    if head.startswith(b"PAR1"):
        raise LogFormatError(f"{name}: this is a Parquet file, not CSV; "
                             "rename it to *.parquet")
    if b"\x00" in head:
        raise LogFormatError(f"{name}: binary content, not a CSV text file")
    try:
        text = codecs.getincrementaldecoder("utf-8")().decode(head, final=False)
    except UnicodeDecodeError as e:
        raise LogFormatError(f"{name}: not UTF-8 text (bad byte at offset {e.start}); "
                             "save the CSV as UTF-8") from None
    text = text.lstrip("\ufeff")
    stripped = text.lstrip()
    if stripped[:1] in ("{", "["):
        raise LogFormatError(f"{name}: content looks like JSON, not CSV; "
                             "a log is comma-separated text with one header row")
    first = text.splitlines()[0] if text else ""
    if first.strip() == "":
        raise LogFormatError(f"{name}: no header row (the first line is empty); "
                             "the first line must name the columns")
    try:
        names = next(csv.reader([first]))
    except csv.Error as e:
        raise LogFormatError(f"{name}: unreadable header line: {_one_line(e)}") from None
    if len(names) == 1:
        for sep, label in ((";", "semicolons"), ("\t", "tabs")):
            if sep in first:
                raise LogFormatError(f"{name}: header is separated by {label}; "
                                     "a log must be comma separated")
    _check_names(_Ctx(name), names)
    return names


def _csv_line_counter(path: Path, gz: bool) -> Callable[[int], int | None]:
    """Return a function giving the physical line number of a data row (0-based).

    Blank lines are skipped like the CSV reader does; quoted fields spanning lines are
    not expected in a log (the number would then be approximate).
    """
    cache: dict[int, int | None] = {}

    def line_of(row0: int) -> int | None:
        if row0 not in cache:
            result = None
            try:
                with _open_binary(path, gz) as f:
                    rec = -1  # the header is record -1
                    for lineno, line in enumerate(f, start=1):
                        if not line.strip():
                            continue
                        if rec == row0:
                            result = lineno
                            break
                        rec += 1
            except Exception:  # noqa: BLE001 - only a message detail
                result = None
            cache[row0] = result
        return cache[row0]

    return line_of


def _describe_cell(raw: str) -> str:
    s = raw.strip()
    if s == "":
        return "value is empty (a number is required); fill it in or drop the row"
    if s.lower() in _NONFINITE_WORDS:
        return f"value '{_one_line(raw, 40)}' is not a finite number"
    if re.fullmatch(_NUMBER_RE, raw):
        return f"value '{_one_line(raw, 40)}' is not a finite number (out of range)"
    return f"value '{_one_line(raw, 40)}' is not a number"


def _raw_numeric_text(path: Path, gz: bool, numeric: list[str]) -> dict[str, list | Any]:
    """Read the numeric columns as text (pyarrow's fast reader, else pandas)."""
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv

        with pa.input_stream(str(path), compression="gzip" if gz else None) as stream:
            table = pacsv.read_csv(stream, convert_options=pacsv.ConvertOptions(
                include_columns=numeric, column_types={c: pa.string() for c in numeric},
                strings_can_be_null=False, quoted_strings_can_be_null=False))
        return {c: table.column(c) for c in numeric}
    except Exception:  # noqa: BLE001 - fall back on pandas
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            raw = pd.read_csv(path, usecols=numeric, dtype=str, keep_default_na=False,
                              na_filter=False, engine="c", encoding="utf-8",
                              compression="gzip" if gz else None)
        return {c: raw[c].astype(object).to_numpy() for c in numeric}


def _first_bad_text(values: Any) -> int | None:
    """Index of the first text cell that is not a finite number, or None."""
    try:
        import pyarrow as pa
        import pyarrow.compute as pc

        if isinstance(values, (pa.ChunkedArray, pa.Array)):
            ok = pc.match_substring_regex(values, "^" + _NUMBER_RE + "$")
            ok = ok.to_numpy(zero_copy_only=False).astype(bool)
            txt = pc.if_else(pa.array(ok), values, "nan")
            vals = pc.cast(pc.utf8_trim_whitespace(txt), pa.float64()).to_numpy(
                zero_copy_only=False)
            bad = ~(ok & np.isfinite(vals))
            return int(np.argmax(bad)) if bad.any() else None
    except Exception:  # noqa: BLE001 - fall back on the slow loop
        values = values.to_pylist() if hasattr(values, "to_pylist") else values
    for i, v in enumerate(values):
        v = str(v)
        if not re.fullmatch(_NUMBER_RE, v) or not math.isfinite(float(v)):
            return i
    return None


def _locate_bad_csv_value(path: Path, gz: bool, numeric: list[str], ctx: _Ctx,
                          hint: str) -> LogFormatError:
    """Slow path: read the numeric columns as text and find the first bad cell."""
    try:
        raw = _raw_numeric_text(path, gz, numeric)
    except Exception:  # noqa: BLE001
        raw = {}
    for c in raw:
        i = _first_bad_text(raw[c])
        if i is not None:
            cell = raw[c][i]
            cell = cell.as_py() if hasattr(cell, "as_py") else cell
            what = _describe_cell(str(cell))
            if i == len(raw[c]) - 1 and _ends_without_newline(path, gz):
                what += " (the last line looks cut off: was the writer killed?)"
            return ctx.error(what, c, i)
    return ctx.error(f"a value is not a finite number ({_one_line(hint, 120)})")


def _ends_without_newline(path: Path, gz: bool) -> bool:
    try:
        if gz:
            return False
        with open(path, "rb") as f:
            f.seek(-1, os.SEEK_END)
            return f.read(1) not in (b"\n", b"\r")
    except OSError:
        return False


def _last_line_cut(path: Path, gz: bool, n_fields: int) -> bool:
    """True when the file ends without a newline in a row with missing or empty fields."""
    try:
        if gz:
            import gzip

            with gzip.open(path, "rb") as fh:
                tail = fh.read()[-65536:]
        else:
            with open(path, "rb") as fh:
                size = fh.seek(0, os.SEEK_END)
                fh.seek(max(size - 65536, 0))
                tail = fh.read()
    except (OSError, EOFError):
        return False
    if not tail or tail.endswith(b"\n"):
        return False
    last = tail.rsplit(b"\n", 1)[-1].rstrip(b"\r")
    fields = last.split(b",")
    return len(fields) < n_fields or any(not f.strip() for f in fields)


def _read_csv(path: Path, gz: bool) -> pd.DataFrame:
    name = path.name
    names = _sniff_csv(path, gz)
    numeric = [c for c in _KNOWN if c in names]
    ctx = _Ctx(name, _csv_line_counter(path, gz))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            df = pd.read_csv(path, dtype={c: "float64" for c in numeric}, engine="c",
                             encoding="utf-8", compression="gzip" if gz else None)
    except ValueError as e:
        msg = str(e)
        m = re.search(r"Expected (\d+) fields in line (\d+), saw (\d+)", msg)
        if m:
            raise LogFormatError(
                f"{name}: line {m.group(2)}: {m.group(3)} fields where the header has "
                f"{m.group(1)}; check for extra commas") from None
        if isinstance(e, UnicodeDecodeError):
            raise LogFormatError(f"{name}: not UTF-8 text (bad byte); save the CSV as "
                                 "UTF-8") from None
        if isinstance(e, pd.errors.EmptyDataError):
            raise LogFormatError(f"{name}: no header row; the first line must name the "
                                 "columns") from None
        if isinstance(e, pd.errors.ParserError):
            raise LogFormatError(f"{name}: not a readable CSV: {_one_line(msg, 150)}") from None
        raise _locate_bad_csv_value(path, gz, numeric, ctx, msg) from None
    except (OSError, EOFError) as e:
        raise LogFormatError(f"{name}: cannot read: {_one_line(e)}") from None
    if list(df.columns) != names:
        raise ctx.error("the header could not be read consistently (quoted names?); "
                        "write the header as plain comma-separated names")
    if len(df) > 1 and _last_line_cut(path, gz, len(names)):
        # a streaming writer killed mid-write (Linux may cut a large write at a page when
        # SIGKILL arrives): the incomplete last row is dropped, the rest is the log
        df = df.iloc[:-1]
    if len(df) == 0:
        raise ctx.error("no data rows (only a header); a log needs at least 2 s of samples")
    for c in numeric:
        if not np.isfinite(df[c].to_numpy()).all():
            raise _locate_bad_csv_value(path, gz, numeric, ctx, "NaN or infinity")
    cols = {c: df[c].to_numpy(dtype=np.float64) for c in numeric}
    _validate(ctx, cols, len(df))
    return _assemble(cols, df, names)


def _assemble(cols: dict[str, np.ndarray], frame: pd.DataFrame | None,
              names: list[str]) -> pd.DataFrame:
    out: dict[str, Any] = {}
    for c in _order(names):
        if c in cols:
            out[c] = cols[c].astype(np.int64) if c == "lane_index" else cols[c]
        else:
            out[c] = frame[c].reset_index(drop=True)
    return pd.DataFrame(out)


# --------------------------------------------------------------------------------------
# reading Parquet
# --------------------------------------------------------------------------------------

def _read_parquet(path: Path) -> pd.DataFrame:
    name = path.name
    with open(path, "rb") as f:
        head = f.read(4)
        size = f.seek(0, os.SEEK_END)
        f.seek(max(0, size - 4))
        tail = f.read(4)
    if head != b"PAR1" or tail != b"PAR1" or size < 12:
        with open(path, "rb") as f:
            start = f.read(512)
        hint = ""
        if b"\x00" not in start:
            try:
                s = start.decode("utf-8", errors="strict").lstrip("\ufeff").lstrip()
                if s[:1] in ("{", "["):
                    hint = " (it looks like JSON)"
                elif "," in s.split("\n", 1)[0]:
                    hint = " (it looks like CSV text: rename it to *.csv)"
            except UnicodeDecodeError:
                pass
        if head == b"PAR1":
            hint = " (it is cut off: the Parquet footer is missing)"
        raise LogFormatError(f"{name}: not a Parquet file{hint}")

    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        pf = pq.ParquetFile(path)
        schema = pf.schema_arrow
    except Exception as e:  # noqa: BLE001 - any pyarrow failure is a bad file
        raise LogFormatError(f"{name}: unreadable Parquet file: {_one_line(e, 150)}") from None
    names = list(schema.names)
    ctx = _Ctx(name)
    _check_names(ctx, names)
    numeric = [c for c in _KNOWN if c in names]
    for c in numeric:
        t = schema.field(c).type
        if not (pa.types.is_floating(t) or pa.types.is_integer(t)):
            raise ctx.error(f"has Parquet type {t}, expected a number (double); "
                            "write the column as numbers, not text", c)
    try:
        table = pf.read()
    except Exception as e:  # noqa: BLE001
        raise LogFormatError(f"{name}: unreadable Parquet data: {_one_line(e, 150)}") from None
    n = table.num_rows
    if n == 0:
        raise ctx.error("no data rows; a log needs at least 2 s of samples")
    cols: dict[str, np.ndarray] = {}
    for c in numeric:
        col = table.column(c)
        if col.null_count:
            import pyarrow.compute as pc
            i = int(np.argmax(pc.is_null(col).to_numpy(zero_copy_only=False)))
            raise ctx.error("value is missing (null); fill it in or drop the row", c, i)
        arr = col.cast(pa.float64(), safe=False).to_numpy().astype(np.float64, copy=False)
        _check_finite(ctx, c, arr)
        cols[c] = arr
    _validate(ctx, cols, n)
    # a table index saved by pandas (``__index_level_0__``) is not a log column
    names = [c for c in names if not (c.startswith("__index_level_") and c.endswith("__"))]
    extras = [c for c in names if c not in _KNOWN]
    frame = None
    if extras:
        try:
            frame = table.select(extras).replace_schema_metadata(None).to_pandas()
        except Exception as e:  # noqa: BLE001
            raise LogFormatError(
                f"{name}: extra columns cannot be read: {_one_line(e, 150)}") from None
    return _assemble(cols, frame, names)


# --------------------------------------------------------------------------------------
# public reading
# --------------------------------------------------------------------------------------

def read_log(path: str | os.PathLike) -> Log:
    """Read and validate a driving log in the ``nlk-log/1`` format.

    Parameters
    ----------
    path : str or path-like
        ``NAME.csv``, ``NAME.csv.gz`` or ``NAME.parquet``. The sidecar
        ``NAME.meta.json`` is read if it exists.

    Returns
    -------
    Log
        The samples (float64 columns, ``lane_index`` int64, extra columns kept) and the
        metadata.

    Raises
    ------
    LogFormatError
        For every fault of the file or its sidecar (see the module docstring), with a
        one-line message naming the file, the column and/or row and the fault.
    """
    p = Path(path)
    name = p.name or str(p)
    suf = _check_suffix(p)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise LogFormatError(f"{name}: no such file ({p}); check the path") from None
    except OSError as e:
        raise LogFormatError(f"{name}: cannot access: {_one_line(e.strerror or e)}") from None
    if not p.is_file():
        raise LogFormatError(f"{name}: is not a regular file ({p})")
    if not os.access(p, os.R_OK):
        raise LogFormatError(f"{name}: permission denied: the file is not readable")
    if st.st_size == 0:
        raise LogFormatError(f"{name}: file is empty (0 bytes); no header, no data")
    meta = read_sidecar(p)
    try:
        if suf == ".parquet":
            data = _read_parquet(p)
        else:
            data = _read_csv(p, gz=(suf == ".csv.gz"))
    except LogFormatError:
        raise
    except MemoryError:
        raise
    except PermissionError:
        raise LogFormatError(f"{name}: permission denied: the file is not readable") from None
    except Exception as e:  # noqa: BLE001 - a bad file never gives a traceback
        raise LogFormatError(f"{name}: unreadable log: {type(e).__name__}: "
                             f"{_one_line(e, 150)}") from None
    return Log(path=p, data=data, meta=meta)


# --------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------

def _to_columns(data: object, ctx: _Ctx) -> dict[str, np.ndarray | pd.Series]:
    if isinstance(data, pd.DataFrame):
        if data.columns.has_duplicates:
            dup = data.columns[data.columns.duplicated()][0]
            raise ctx.error(f"column '{dup}' appears twice")
        cols = {c: data[c].reset_index(drop=True) for c in data.columns}
    elif isinstance(data, Mapping):
        cols = {}
        for k, v in data.items():
            if isinstance(v, pd.Series):
                cols[k] = v.reset_index(drop=True)
            else:
                a = np.asarray(v)
                cols[k] = a.reshape(1) if a.ndim == 0 else a
    else:
        raise ctx.error(f"data must be a pandas DataFrame or a dict of arrays, "
                        f"not {type(data).__name__}")
    _check_names(ctx, list(cols))
    lengths = {k: len(v) for k, v in cols.items()}
    for k, v in cols.items():
        if getattr(v, "ndim", 1) != 1:
            raise ctx.error(f"must be one-dimensional, has shape {np.shape(v)}", k)
    if len(set(lengths.values())) > 1:
        ref = lengths["time_s"]
        k = next(k for k, v in lengths.items() if v != ref)
        raise ctx.error(f"has {lengths[k]} values but time_s has {ref}; all columns "
                        "need one value per sample", k)
    return cols


def _as_float(ctx: _Ctx, name: str, v: Any, row_offset: int = 0) -> np.ndarray:
    """Convert one column of in-memory data to float64, refusing non-numbers."""
    if isinstance(v, pd.Series):
        if pd.api.types.is_numeric_dtype(v.dtype) and not pd.api.types.is_bool_dtype(v.dtype):
            a = v.to_numpy(dtype=np.float64, na_value=np.nan)
        else:
            a = v.to_numpy(dtype=object)
    else:
        a = np.asarray(v)
    if a.dtype.kind in "fiu":
        arr = a.astype(np.float64)
    else:
        flat = list(a)
        vals = np.empty(len(flat), dtype=np.float64)
        for i, x in enumerate(flat):
            if x is None or x is pd.NA or (isinstance(x, str) and x.strip() == ""):
                raise ctx.error("value is empty (a number is required)", name, row_offset + i)
            if isinstance(x, (bool, np.bool_, str, bytes)):
                raise ctx.error(f"value {_one_line(repr(x), 40)} is not a number", name,
                                row_offset + i)
            try:
                vals[i] = float(x)
            except (TypeError, ValueError):
                raise ctx.error(f"value {_one_line(repr(x), 40)} is not a number", name,
                                row_offset + i) from None
        arr = vals
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.argmax(bad))
        raise ctx.error(f"value {_num(arr[i])} is not a finite number", name, row_offset + i)
    return arr


def _prepare(data: object, ctx: _Ctx, row_offset: int = 0
             ) -> tuple[dict[str, np.ndarray], dict[str, Any], list[str]]:
    cols = _to_columns(data, ctx)
    names = _order(cols)
    num = {c: _as_float(ctx, c, cols[c], row_offset) for c in names if c in _KNOWN}
    extras = {c: cols[c] for c in names if c not in _KNOWN}
    return num, extras, names


def _csv_header(names: list[str]) -> bytes:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(names)
    return buf.getvalue().encode("utf-8")


def _csv_body(num: dict[str, np.ndarray], extras: dict[str, Any], names: list[str]) -> bytes:
    """Format rows as CSV without header: shortest round-trip floats, time to 1 us."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    arrays = []
    for c in names:
        if c in num:
            v = num[c]
            if c == "time_s":
                v = np.rint(v * 1e6) / 1e6
            elif c == "lane_index":
                v = v.astype(np.int64)
            arrays.append(pa.array(v))
        else:
            arrays.append(_extra_array(extras[c]))
    table = pa.Table.from_arrays(arrays, names=names)
    if table.num_rows == 0:
        return b""
    buf = io.BytesIO()
    pacsv.write_csv(table, buf, write_options=pacsv.WriteOptions(
        include_header=False, quoting_style="needed", batch_size=65536))
    return buf.getvalue()


def _extra_array(v: Any):
    """An extra column as a pyarrow array (strings always as ``string``)."""
    import pyarrow as pa

    if isinstance(v, pd.Series) and v.dtype == object:
        v = v.to_numpy()
    arr = pa.array(v)
    if pa.types.is_large_string(arr.type):
        arr = arr.cast(pa.string())
    return arr


def _parquet_bytes(num: dict[str, np.ndarray], extras: dict[str, Any], names: list[str]
                   ) -> bytes:
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = []
    for c in names:
        if c in num:
            v = num[c].astype(np.int64) if c == "lane_index" else num[c]
            arrays.append(pa.array(v))
        else:
            arrays.append(_extra_array(extras[c]))
    table = pa.Table.from_arrays(arrays, names=names)
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return buf.getvalue()


def _temp_name(target: Path) -> Path:
    return target.with_name(f".{target.name}.{os.getpid()}.{os.urandom(4).hex()}.tmp")


def _write_atomic(target: Path, payload: bytes | Callable[[Any], None]) -> None:
    """Write ``payload`` to a temp file beside ``target``, fsync, then rename over it."""
    tmp = _temp_name(target)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            if callable(payload):
                payload(f)
            else:
                f.write(payload)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(target.parent)


def _fsync_dir(folder: Path) -> None:
    try:
        dfd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


def _meta_bytes(meta: dict) -> bytes:
    meta = {"format": FORMAT, **meta}
    try:
        text = json.dumps(meta, indent=2, ensure_ascii=False, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise LogFormatError(f"metadata cannot be written as JSON: {_one_line(e)}") from None
    return (text + "\n").encode("utf-8")


def write_log(path: str | os.PathLike, data: pd.DataFrame | Mapping[str, Any],
              meta: Mapping[str, Any] | None = None) -> Path:
    """Write a driving log atomically, after checking it against the format.

    Parameters
    ----------
    path : str or path-like
        ``NAME.csv``, ``NAME.csv.gz`` or ``NAME.parquet``; the suffix chooses the format.
    data : pandas.DataFrame or dict of array-like
        One value per sample and column; must pass every check of :func:`read_log`
        (required columns, finite numbers, time strictly increasing over at least 2 s at
        a uniform 10 Hz to 1 kHz rate, ...).
    meta : dict, optional
        Sidecar metadata, written atomically to ``NAME.meta.json`` with
        ``"format": "nlk-log/1"`` added if missing. ``None`` writes no sidecar and leaves
        an existing one untouched.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    LogFormatError
        The data or metadata break the format, or the file cannot be written. Nothing
        is written then: no file, no temporary file, and an existing file is unchanged.

    Notes
    -----
    Columns are written in the order: required, known optional present, others. CSV
    numbers use the shortest text that reads back to the same float64 (exact round
    trip); ``time_s`` is rounded to 1 microsecond. The same input gives byte-identical
    files. ``lane_index`` is written as integers.
    """
    p = Path(path)
    suf = _check_suffix(p)
    ctx = _Ctx(f"{p.name} (refusing to write)")
    num, extras, names = _prepare(data, ctx)
    _validate(ctx, num, len(num["time_s"]))
    meta_payload = None
    if meta is not None:
        meta_payload = _meta_bytes(_check_meta(meta, f"{sidecar_path(p).name} "
                                               "(refusing to write)"))
    if not p.parent.is_dir():
        raise LogFormatError(f"{p.name}: cannot write: folder {p.parent} does not exist")
    try:
        if suf == ".parquet":
            payload: bytes | Callable[[Any], None] = _parquet_bytes(num, extras, names)
        else:
            body = _csv_header(names) + _csv_body(num, extras, names)
            if suf == ".csv.gz":
                def payload(f, body=body):  # noqa: ANN001
                    with gzip.GzipFile(filename="", mode="wb", fileobj=f, mtime=0) as g:
                        g.write(body)
            else:
                payload = body
    except LogFormatError:
        raise
    except Exception as e:  # noqa: BLE001 - e.g. an extra column pyarrow cannot store
        raise LogFormatError(f"{p.name}: cannot encode the data: {_one_line(e, 150)}") from None
    try:
        _write_atomic(p, payload)
        if meta_payload is not None:
            _write_atomic(sidecar_path(p), meta_payload)
    except OSError as e:
        raise LogFormatError(f"{p.name}: cannot write: {_one_line(e.strerror or e)}") from None
    return p


# --------------------------------------------------------------------------------------
# streaming
# --------------------------------------------------------------------------------------

def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return True
    return True


@contextmanager
def _signals_deferred():
    """Hold back SIGINT and SIGTERM for the block (main thread); a signal that arrives
    meanwhile is raised again, to the handler in place before, when the block ends.

    The Python handlers are swapped, not the thread's signal mask: a process-directed signal
    goes to any thread that does not block it (numba's or libsumo's workers), and CPython
    then runs the handler in the main thread at once, mask or not."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []

    def hold(signum, frame):
        got.append(signum)

    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) is None:   # a handler set outside Python: cannot be restored
            continue
        try:
            old[sig] = signal.signal(sig, hold)
        except (ValueError, OSError):     # not settable here: leave it as it is
            pass
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        for sig in dict.fromkeys(got):
            signal.raise_signal(sig)


class LogWriter:
    """Streaming CSV writer for long runs.

    The header is written when the writer opens; rows are buffered and written in whole
    lines with one ``write`` call per flush, so a process killed at any moment (even by
    SIGKILL) leaves a CSV that :func:`read_log` accepts with every flushed row (if at
    least 2 s were flushed). By default a flush happens once 1000 rows or 1 s of log
    time are pending, so a killed run loses at most about the last second of each log,
    however fast it simulates. The data are fsync'ed at most once per ``fsync_every_s``
    and at :meth:`close`.

    Parameters
    ----------
    path : str or path-like
        ``NAME.csv`` (streaming writes plain CSV only). An existing file is replaced.
    columns : sequence of str
        Column names; must include every required column. Written in the order
        required, known optional, others.
    meta : dict, optional
        Sidecar metadata, written atomically to ``NAME.meta.json`` at open.
    flush_every_rows : int, optional
        Write buffered rows to the file once this many are pending (default 1000).
    flush_every_s : float, optional
        Also write buffered rows once they span this much *log* time (``time_s`` of the
        last pending row minus the last row written, s), so a run killed at any moment
        loses at most about this much of every log however fast it runs. Default 1.0 when
        ``flush_every_rows`` is not given either; giving only ``flush_every_rows`` flushes
        by row count alone. ``None`` with an explicit ``flush_every_rows`` disables it.
    fsync_every_s : float, optional
        Least time between two fsyncs, s (default 1.0).

    Raises
    ------
    LogFormatError
        Bad columns or metadata, a path that is not ``*.csv``, or a path another writer
        has open (the lock file ``NAME.csv.lock`` exists and its process is alive).

    Notes
    -----
    Each appended block is checked (declared columns, finite numbers, time strictly
    increasing across blocks, lane rules); a refused block writes nothing and the writer
    stays usable. Rate uniformity and the 2 s minimum are checked by :func:`read_log`.
    The lock holds ``PID HOST``; a lock left by a dead process on the same host is
    removed and taken over.
    """

    def __init__(self, path: str | os.PathLike, columns: Iterable[str],
                 meta: Mapping[str, Any] | None = None, flush_every_rows: int | None = None,
                 fsync_every_s: float = 1.0, flush_every_s: float | None = None):
        self.path = Path(path)
        self._fd: int | None = None
        self._lock_held = False
        self._pending: list[bytes] = []
        self._pending_rows = 0
        self.rows_written = 0
        self._last_time: float | None = None
        self._last_fsync = _time.monotonic()
        self._fsync_every_s = float(fsync_every_s)
        if flush_every_rows is None:
            flush_every_rows = 1000
            if flush_every_s is None:
                flush_every_s = 1.0
        self.flush_every_rows = max(1, int(flush_every_rows))
        self.flush_every_s = None if flush_every_s is None else float(flush_every_s)
        self._written_time: float | None = None   # time_s of the last row in the file
        self._first_pending_time: float | None = None
        name = self.path.name
        if not name.lower().endswith(".csv"):
            raise LogFormatError(f"{name}: LogWriter writes plain CSV only; name the file "
                                 "*.csv (use write_log for Parquet or .csv.gz)")
        cols = list(columns)
        _check_names(_Ctx(name), cols)
        self.columns: tuple[str, ...] = tuple(_order(cols))
        meta_payload = None
        if meta is not None:
            meta_payload = _meta_bytes(_check_meta(meta, sidecar_path(self.path).name))
        self.lock_path = self.path.with_name(name + ".lock")
        self._acquire_lock()
        try:
            if meta_payload is not None:
                _write_atomic(sidecar_path(self.path), meta_payload)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
            self._write_all(_csv_header(list(self.columns)))
        except OSError as e:
            self._close_fd()
            self._release_lock()
            raise LogFormatError(f"{name}: cannot open for writing: "
                                 f"{_one_line(e.strerror or e)}") from None
        except BaseException:
            self._close_fd()
            self._release_lock()
            raise

    # ---- lock ----
    def _acquire_lock(self) -> None:
        host = socket.gethostname()
        for _attempt in range(2):
            try:
                fd = os.open(self.lock_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                owner = self._lock_owner()
                if owner is not None and owner[1] == host and not _pid_alive(owner[0]):
                    try:  # stale: its process is gone
                        os.unlink(self.lock_path)
                    except FileNotFoundError:
                        pass
                    continue
                who = f"process {owner[0]} on {owner[1]}" if owner else "another writer"
                raise LogFormatError(
                    f"{self.path.name}: already open by another LogWriter ({who}); close it "
                    f"first, or delete {self.lock_path.name} if no writer runs") from None
            except OSError as e:
                raise LogFormatError(f"{self.path.name}: cannot create lock "
                                     f"{self.lock_path.name}: {_one_line(e.strerror or e)}"
                                     ) from None
            try:
                os.write(fd, f"{os.getpid()} {host}\n".encode())
            finally:
                os.close(fd)
            self._lock_held = True
            return
        raise LogFormatError(f"{self.path.name}: cannot take the lock "
                             f"{self.lock_path.name}; delete it if no writer runs")

    def _lock_owner(self) -> tuple[int, str] | None:
        try:
            parts = self.lock_path.read_text().split()
            return int(parts[0]), parts[1]
        except (OSError, ValueError, IndexError):
            return None

    def _release_lock(self) -> None:
        if self._lock_held:
            self._lock_held = False
            try:
                os.unlink(self.lock_path)
            except OSError:
                pass

    # ---- io ----
    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]

    def _close_fd(self) -> None:
        if self._fd is not None:
            try:
                os.close(self._fd)
            finally:
                self._fd = None

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._fd is None

    def append(self, block: pd.DataFrame | Mapping[str, Any]) -> None:
        """Append a block of samples.

        Parameters
        ----------
        block : pandas.DataFrame or dict of array-like or scalars
            Exactly the declared columns, one value per sample (scalars for one row).

        Raises
        ------
        LogFormatError
            The block breaks the format; nothing of it is written.
        """
        if self.closed:
            raise LogFormatError(f"{self.path.name}: LogWriter is closed")
        start = self.rows_written + self._pending_rows
        ctx = _Ctx(f"{self.path.name} (block refused)")
        keys = list(block.columns) if isinstance(block, pd.DataFrame) else list(block)
        missing = [c for c in self.columns if c not in keys]
        unknown = [c for c in keys if c not in self.columns]
        if missing:
            raise ctx.error("missing column(s) " + ", ".join(f"'{c}'" for c in missing))
        if unknown:
            raise ctx.error("column(s) " + ", ".join(f"'{c}'" for c in unknown)
                            + " were not declared when the writer opened")
        cols = _to_columns(block, ctx)
        names = list(self.columns)
        num = {c: _as_float(ctx, c, cols[c], start) for c in names if c in _KNOWN}
        extras = {c: cols[c] for c in names if c not in _KNOWN}
        n = len(num["time_s"])
        if n == 0:
            return
        t = num["time_s"]
        tt = t if self._last_time is None else np.concatenate(([self._last_time], t))
        dt = np.diff(tt)
        bad = dt <= 0
        if bad.any():
            i = int(np.argmax(bad))
            row0 = start + i + (0 if self._last_time is not None else 1)
            raise ctx.error(f"time {_num(tt[i + 1])} is not after the previous "
                            f"time {_num(tt[i])}; time_s must strictly increase",
                            "time_s", row0)
        if "lane_index" in num:
            li = num["lane_index"]
            b = (li != np.round(li)) | (li < 0)
            if b.any():
                i = int(np.argmax(b))
                raise ctx.error(f"lane index {_num(li[i])} is not an integer >= 0",
                                "lane_index", start + i)
        if "lane_width_m" in num:
            b = num["lane_width_m"] <= 0
            if b.any():
                i = int(np.argmax(b))
                raise ctx.error(f"lane width {_num(num['lane_width_m'][i])} m is not "
                                "positive", "lane_width_m", start + i)
        try:
            body = _csv_body(num, extras, names)
        except Exception as e:  # noqa: BLE001
            raise ctx.error(f"cannot encode the block: {_one_line(e, 150)}") from None
        self._pending.append(body)
        if self._first_pending_time is None:
            self._first_pending_time = float(t[0])
        self._pending_rows += n
        self._last_time = float(t[-1])
        if self._pending_rows >= self.flush_every_rows:
            self.flush()
        elif self.flush_every_s is not None:
            since = self._written_time if self._written_time is not None else self._first_pending_time
            if self._last_time - since >= self.flush_every_s - 1e-9:
                self.flush()

    def flush(self, fsync: bool = False) -> None:
        """Write every pending row to the file (one write of whole lines).

        Parameters
        ----------
        fsync : bool, optional
            Also fsync now (otherwise at most once per ``fsync_every_s``).
        """
        if self.closed:
            return
        if self._pending:
            # a Ctrl-C between the write and the bookkeeping would write these rows twice
            # at close: the two happen with SIGINT/SIGTERM held back (delivered just after)
            with _signals_deferred():
                data = b"".join(self._pending)
                self._write_all(data)
                self.rows_written += self._pending_rows
                self._pending.clear()
                self._pending_rows = 0
                self._written_time = self._last_time
                self._first_pending_time = None
        now = _time.monotonic()
        if fsync or now - self._last_fsync >= self._fsync_every_s:
            os.fsync(self._fd)
            self._last_fsync = now

    def close(self) -> None:
        """Flush, fsync, close the file and remove the lock. Calling it again does nothing."""
        if self.closed:
            self._release_lock()
            return
        try:
            self.flush(fsync=True)
        finally:
            self._close_fd()
            self._release_lock()

    def __enter__(self) -> "LogWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self.closed else "open"
        return f"LogWriter({str(self.path)!r}, {state}, rows_written={self.rows_written})"
