"""Laboratory data for calibration: a validated container and its readers/writers.

Conventions (the same as the simulator output):

* strain in percent, **compression positive** (``eps_vol_pct > 0`` is contraction);
* stress in kPa, shear modulus in MPa; ``void_ratio``, ``bond_ratio`` and
  ``stress_ratio`` (q/p) are dimensionless;
* ``eps_axial_pct`` is always present and is by default the abscissa, strictly
  increasing.

Every validation failure raises :class:`DataError`, whose message names the file
(or test), the column or field, the offending value and what is allowed.

This module is pure numpy: it must not import jax.
"""

from __future__ import annotations

import difflib
import math
import os
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from micromech._atomic import atomic_write

__all__ = [
    "COLUMNS",
    "KFSDB_CITATION",
    "DataError",
    "LabTest",
    "kfsdb_dir",
    "load_kfsdb_drained",
    "read_csv",
    "read_kfsdb_drained",
    "read_kfsdb_oedometer",
    "read_kfsdb_programme",
    "write_csv",
]

#: Known column names and their units ("-" = dimensionless).
COLUMNS: dict[str, str] = {
    "eps_axial_pct": "%",
    "eps_vol_pct": "%",
    "q_kPa": "kPa",
    "p_kPa": "kPa",
    "u_kPa": "kPa",
    "void_ratio": "-",
    "G_MPa": "MPa",
    "bond_ratio": "-",
    "eps_radial_pct": "%",
    "sigma_axial_kPa": "kPa",
    "sigma_radial_kPa": "kPa",
    "eps_q_pct": "%",
    "stress_ratio": "-",
    # the rest of what `micromech simulate` writes for the axisymmetric scenes, so that
    # its CSV reads back as data
    "phi_mob_deg": "deg",
    "w_plastic_kPa": "kPa",
    "step": "-",
}

STRAIN = "eps_axial_pct"

KFSDB_CITATION = (
    "Wichtmann, T. & Triantafyllidis, T. (2016). An experimental database for the "
    "development, calibration and verification of constitutive models for sand with "
    "focus to cyclic loading: part I - tests with monotonic loading and stress cycles. "
    "Acta Geotechnica 11:739-761, doi:10.1007/s11440-015-0402-z; via the CC-BY-4.0 "
    '"Sand Triaxial Test Database" (H. Wang, 2026, 4TU.ResearchData '
    "doi:10.4121/086847a6-ba39-4d66-973b-6b93028c7ad8)."
)

_UNIT_SUFFIX = {"%": "pct", "kPa": "kPa", "MPa": "MPa", "deg": "deg", "-": ""}
_META_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]*\Z")


class DataError(ValueError):
    """Invalid or unreadable laboratory data.

    The message names the file (or test), the column/field, the offending value
    and what is allowed.
    """


# --------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------

RowLabel = Callable[[int], str]


def _index_label(i: int) -> str:
    return f"row index {i}"


def _line_labels(line_nos: list[int]) -> RowLabel:
    """Row labels naming the file line and the 1-based data row."""
    return lambda i: f"line {line_nos[i]} (data row {i + 1})"


def _count(n: int, noun: str) -> str:
    """``1 value``, ``3 values``: a count with its noun in the right number."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _ragged(where: str, lineno: int, n: int) -> str:
    """The start of a ragged-row message: file, line and the row's number of values."""
    return f"{where}: line {lineno}: ragged row with {_count(n, 'value')}"


def _check_name(name: str, where: str) -> None:
    """Raise DataError unless `name` is a known column (with a hint if close)."""
    if name in COLUMNS:
        return
    allowed = ", ".join(COLUMNS)
    low = str(name).lower()
    by_lower = {k.lower(): k for k in COLUMNS}
    hint = ""
    if low in by_lower:
        hint = f" (wrong case: use {by_lower[low]!r})"
    else:
        for known, unit in COLUMNS.items():
            suffix = _UNIT_SUFFIX[unit]
            if not suffix:
                continue
            base = known[: -len(suffix) - 1].lower()
            if low == base:
                hint = f" (missing unit: use {known!r}, unit {unit})"
            elif low.startswith(base + "_"):
                hint = f" (wrong unit: use {known!r}, unit {unit})"
            if hint:
                break
        else:
            close = difflib.get_close_matches(str(name), COLUMNS, n=1)
            if close:
                hint = f" (did you mean {close[0]!r}?)"
    raise DataError(f"{where}: unknown column {name!r}{hint}; allowed columns: {allowed}")


def _check_finite(
    values: np.ndarray, column: str, where: str, label: RowLabel, *, gaps: bool = False
) -> None:
    """Raise DataError at the first value that is not a finite number; ``gaps``: NaN
    (a reading not taken there) is allowed, inf still not."""
    bad = np.flatnonzero(np.isinf(values) if gaps else ~np.isfinite(values))
    if bad.size:
        i = int(bad[0])
        allowed = (
            "values must be finite numbers, or NaN (an empty field in a CSV) where no "
            "reading was taken"
            if gaps
            else "values must be finite numbers (no NaN or inf)"
        )
        raise DataError(
            f"{where}: {label(i)}, column {column!r}: value {float(values[i])!r} is not "
            f"allowed; {allowed}"
        )


def _check_monotone(
    values: np.ndarray, column: str, where: str, label: RowLabel, *, decreasing_ok: bool
) -> None:
    """Raise DataError unless `values` is strictly monotone.

    Strictly increasing is always allowed; strictly decreasing only if
    `decreasing_ok` (the direction is set by the first step).
    """
    if values.size < 2:
        return
    step = np.diff(values)
    decreasing = decreasing_ok and step[0] < 0
    bad = np.flatnonzero(step >= 0 if decreasing else step <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        rule = "strictly decreasing" if decreasing else "strictly increasing"
        if column == STRAIN and not decreasing:
            rule += (
                " (or, for an extension test, whose strains are never above 0, strictly "
                "decreasing from 0)"
            )
        raise DataError(
            f"{where}: {label(i)}, column {column!r}: value {float(values[i])!r} follows "
            f"{float(values[i - 1])!r} ({label(i - 1)}); the abscissa must be {rule} "
            "(no duplicates or reversals)"
        )


def _check_columns(
    columns: Mapping[str, np.ndarray], abscissa: str, where: str, label: RowLabel
) -> None:
    """Validate names, lengths, finiteness and the abscissa of a column set."""
    for name in columns:
        _check_name(name, where)
    if STRAIN not in columns:
        raise DataError(
            f"{where}: missing column {STRAIN!r}; it is required (axial strain, %, "
            f"compression positive); present: {', '.join(columns) or 'none'}"
        )
    if abscissa not in columns:
        raise DataError(
            f"{where}: meta 'abscissa' = {abscissa!r} is not a column; "
            f"allowed: one of {', '.join(columns)}"
        )
    n = len(columns[STRAIN])
    if n == 0:
        raise DataError(f"{where}: no rows; at least one is required")
    for name, values in columns.items():
        if values.ndim != 1 or len(values) != n:
            raise DataError(
                f"{where}: column {name!r} has shape {values.shape}; "
                f"all columns must be 1-D with the length of {STRAIN!r} ({n})"
            )
        # (readings of a quantity may be missing at some strains, bender G between its
        # measurements; the strain and the abscissa place every row, so not theirs)
        _check_finite(values, name, where, label, gaps=name not in (STRAIN, abscissa))
    # (the strain of an extension test falls from 0: it may decrease where it is never
    # positive; any other abscissa, an unloading's stress, may decrease)
    x = columns[abscissa]
    extension = abscissa == STRAIN and bool(np.all(x <= 0))
    _check_monotone(x, abscissa, where, label, decreasing_ok=abscissa != STRAIN or extension)


# --------------------------------------------------------------------------
# container
# --------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class LabTest:
    """One laboratory (or simulated) test as named columns.

    Parameters
    ----------
    name : str
        Test identifier, e.g. ``"TMD21"``.
    columns : dict[str, numpy.ndarray]
        Known column names (see :data:`COLUMNS`) to 1-D float64 arrays of equal
        length. ``eps_axial_pct`` (axial strain, %, compression positive) is
        required. The arrays are copied and made read-only. NaN in a column other
        than ``eps_axial_pct`` and the abscissa is a reading not taken at that row's
        strain (bender-element G measured at a few strains of a test whose stresses
        are read at many): :meth:`readings` gives a column's rows with a value.
    meta : dict
        Free metadata, e.g. ``e0`` (-), ``p0_kpa`` (kPa), ``source``. The key
        ``abscissa`` names the column that must be strictly monotone (default
        ``eps_axial_pct``, which must increase, or decrease where it is never above 0,
        an extension test read from 0; any other abscissa, e.g.
        ``sigma_axial_kPa`` on an unloading branch, may also strictly decrease).

    Raises
    ------
    DataError
        If a column is unknown, missing, ragged, infinite, NaN in the strain or
        the abscissa, or the abscissa is not strictly monotone.
    """

    name: str
    columns: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        cols = {}
        for key, values in self.columns.items():
            try:
                arr = np.array(values, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise DataError(
                    f"test {self.name!r}: column {key!r} is not numeric ({exc}); "
                    "allowed: 1-D sequences of floats"
                ) from None
            arr.setflags(write=False)
            cols[key] = arr
        object.__setattr__(self, "columns", cols)
        object.__setattr__(self, "meta", dict(self.meta))
        _check_columns(cols, self.abscissa, f"test {self.name!r}", _index_label)

    @property
    def abscissa(self) -> str:
        """Name of the strictly monotone column (default ``eps_axial_pct``)."""
        return self.meta.get("abscissa", STRAIN)

    @property
    def strain(self) -> np.ndarray:
        """Axial strain ``eps_axial_pct`` (%, compression positive)."""
        return self.columns[STRAIN]

    @property
    def quantities(self) -> tuple[str, ...]:
        """Names of the columns other than ``eps_axial_pct``, in column order."""
        return tuple(k for k in self.columns if k != STRAIN)

    def readings(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(axial strain, value) of the rows where column ``name`` has a reading (is not
        NaN), in row order."""
        if name not in self.columns:
            raise DataError(
                f"test {self.name!r}: no column {name!r}; allowed: {', '.join(self.columns)}"
            )
        values = self.columns[name]
        taken = ~np.isnan(values)
        return self.strain[taken], values[taken]

    def subset(self, names: Iterable[str]) -> LabTest:
        """Return a new test with `names` (plus the strain and abscissa columns).

        Parameters
        ----------
        names : iterable of str
            Columns to keep.

        Raises
        ------
        DataError
            If a name is not a column of this test.
        """
        names = list(names)
        for n in names:
            if n not in self.columns:
                raise DataError(
                    f"test {self.name!r}: no column {n!r} to select; "
                    f"allowed: {', '.join(self.columns)}"
                )
        keep = {STRAIN, self.abscissa, *names}
        cols = {k: v for k, v in self.columns.items() if k in keep}
        return LabTest(self.name, cols, dict(self.meta))

    def __len__(self) -> int:
        return len(self.strain)


# --------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------


def _read_lines(path: Path) -> list[str]:
    try:
        return path.read_text(encoding="utf-8-sig").split("\n")
    except FileNotFoundError:
        raise DataError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read file ({exc})") from None


def _parse_meta_value(text: str) -> float | str:
    try:
        return float(text)
    except ValueError:
        return text


def _to_float(text: str, where: str, line: int, column: str) -> float:
    try:
        return float(text)
    except ValueError:
        shown = repr(text) if text else "an empty field"
        raise DataError(
            f"{where}: line {line}, column {column!r}: {shown} is not a number; "
            "allowed: decimal numbers such as 1.5 or 2e-3"
        ) from None


def read_csv(path: str | os.PathLike, *, name: str | None = None) -> LabTest:
    """Read a test from a comma-separated file.

    The first non-comment line holds the column names (see :data:`COLUMNS`),
    each further line one row of numbers, separated by commas (a semicolon- or
    tab-delimited header or row is refused, and the message says so). Lines starting with ``#`` are
    comments; comments of the form ``# key = value`` go into ``meta`` (the
    value as float when it parses, else as string). Blank lines are ignored. An
    empty field (or ``nan``) in a column other than ``eps_axial_pct`` and the
    abscissa is a reading not taken at that row's strain, NaN in the column (bender
    G measured at a few strains of the stress-strain curve).

    Parameters
    ----------
    path : path-like
        The file.
    name : str, optional
        Test name; default the file stem.

    Returns
    -------
    LabTest

    Raises
    ------
    DataError
        If the file is missing or unreadable, has no header or no data rows,
        a header or a row with ';' or with tabs and no comma (another delimiter), an
        unknown, duplicated or missing (``eps_axial_pct``) column, a ragged row, a
        non-numeric or infinite value, an empty or NaN strain (or abscissa), or a
        strain that is not strictly increasing. The message names the line and column.
    """
    path = Path(path)
    where = str(path)
    meta: dict = {}
    meta_lines: dict[str, int] = {}
    header: list[str] | None = None
    rows: list[list[float]] = []
    line_nos: list[int] = []
    first_empty: dict[str, int] = {}  # column -> the line of its first empty field
    for lineno, raw in enumerate(_read_lines(path), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            key, sep, value = line[1:].partition("=")
            key = key.strip()
            if sep and _META_KEY.match(key):
                if key in meta:
                    raise DataError(
                        f"{where}: line {lineno}: meta key {key!r} already given on "
                        f"line {meta_lines[key]}; each key is allowed once"
                    )
                meta[key] = _parse_meta_value(value.strip())
                meta_lines[key] = lineno
            continue
        fields = [f.strip() for f in line.split(",")]
        if header is None:
            if ";" in line:  # no column name holds one
                raise DataError(
                    f"{where}: line {lineno}: the header {line!r} holds ';'; the file looks "
                    "semicolon-delimited (as spreadsheets set to a decimal comma export "
                    "CSV); columns must be separated by commas, and numbers written with "
                    "a decimal point (1.5)"
                )
            if "\t" in line and "," not in line:  # ... nor a tab
                raise DataError(
                    f"{where}: line {lineno}: the header {line!r} holds tabs and no comma; "
                    "the file looks tab-delimited; columns must be separated by commas"
                )
            header = fields
            header_line = lineno
            seen: dict[str, int] = {}
            for i, col in enumerate(header):
                if not col:  # (before the duplicate check: two empty names are not a pair)
                    # (a first column without a name, the others named: pandas' index)
                    why = (
                        "the index column that pandas' DataFrame.to_csv writes unless given "
                        "index=False: write the file with index=False, or delete that column"
                        if i == 0 and len(header) > 1 and all(header[1:])
                        else "a trailing comma, or a spreadsheet's empty column?"
                    )
                    raise DataError(
                        f"{where}: line {lineno}: column {i + 1} of the header has no name "
                        f"(header: {line!r}; {why}); every column needs a name"
                    )
                if col in seen:
                    raise DataError(
                        f"{where}: line {lineno}: duplicated column {col!r} "
                        f"(positions {seen[col] + 1} and {i + 1}); each column is "
                        "allowed once"
                    )
                seen[col] = i
                _check_name(col, where)
            if STRAIN not in header:
                raise DataError(
                    f"{where}: line {lineno}: missing column {STRAIN!r}; it is "
                    f"required (axial strain, %); header: {', '.join(header)}"
                )
            continue
        # a row in another delimiter under a comma-separated header (no number holds one)
        other = None
        if ";" in line:
            other = "';'", "semicolon-delimited (as spreadsheets set to a decimal comma export)"
        elif "\t" in line and "," not in line:
            other = "tabs and no comma", "tab-delimited"
        if other is not None:
            raise DataError(
                f"{where}: line {lineno}: the row {line!r} holds {other[0]} (the header, "
                f"line {header_line}, is comma-separated); the row looks {other[1]}; columns "
                "must be separated by commas, and numbers written with a decimal point (1.5)"
            )
        if len(fields) != len(header):
            raise DataError(
                f"{_ragged(where, lineno, len(fields))}; "
                f"the header has {_count(len(header), 'column')} ({', '.join(header)})"
            )
        for f, c in zip(fields, header, strict=True):
            if not f:  # a reading not taken (allowed but in the strain and the abscissa)
                first_empty.setdefault(c, lineno)
        rows.append(
            [
                _to_float(f, where, lineno, c) if f else math.nan
                for f, c in zip(fields, header, strict=True)
            ]
        )
        line_nos.append(lineno)
    if header is None:
        raise DataError(
            f"{where}: empty file (no header line); a header line of column names is required"
        )
    if not rows:
        raise DataError(f"{where}: no data rows after the header; at least one is required")

    table = np.array(rows, dtype=np.float64)
    columns = {col: table[:, j] for j, col in enumerate(header)}
    abscissa = meta.get("abscissa", STRAIN)
    for col in dict.fromkeys((STRAIN, abscissa)):
        if col in first_empty:
            what = "the axial strain" if col == STRAIN else "the abscissa (meta 'abscissa')"
            raise DataError(
                f"{where}: line {first_empty[col]}, column {col!r}: an empty field is not a "
                f"number; {what} is needed in every row, since it places the row's readings "
                "(an empty field elsewhere is a reading not taken)"
            )
    _check_columns(columns, abscissa, where, _line_labels(line_nos))
    return LabTest(path.stem if name is None else name, columns, meta)


def _format_meta(key: object, value: object, path: Path) -> str:
    text = repr(float(value)) if isinstance(value, float) else str(value)
    if not isinstance(key, str) or not _META_KEY.match(key):
        raise DataError(
            f"{path}: meta key {key!r} cannot be written; allowed: names of letters, "
            "digits, '_', '.', '-' not starting with a digit"
        )
    if "\n" in text or "\r" in text:
        raise DataError(
            f"{path}: meta {key!r} = {text!r} cannot be written; "
            "allowed: values without line breaks"
        )
    return f"# {key} = {text}\n"


def write_csv(path: str | os.PathLike, test: LabTest) -> None:
    """Write `test` as a CSV file readable by :func:`read_csv`, atomically.

    The content is written to a temporary file in the target directory and
    moved into place with :func:`os.replace`, so the file is either whole or
    absent (an existing file is left unchanged on failure). Floats are written
    with ``repr`` (round trip exact); meta becomes ``# key = value`` lines and
    reads back as float or string.

    Parameters
    ----------
    path : path-like
        Target file; its directory must exist.
    test : LabTest
        The test to write.

    Raises
    ------
    DataError
        If a meta key or value cannot be represented in a comment line.
    OSError
        If the file cannot be written (e.g. the directory does not exist).
    """
    path = Path(path)
    lines = [_format_meta(k, v, path) for k, v in test.meta.items()]
    names = list(test.columns)
    lines.append(",".join(names) + "\n")
    table = np.column_stack([test.columns[n] for n in names])
    # (a reading not taken, NaN, as an empty field: what read_csv reads back as NaN)
    lines.extend(
        ",".join("" if math.isnan(v) else repr(v) for v in row) + "\n" for row in table.tolist()
    )

    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: directory {path.parent} does not exist")
    atomic_write(path, lambda fh: fh.writelines(lines))


# --------------------------------------------------------------------------
# Karlsruhe fine sand database (KFSDB)
# --------------------------------------------------------------------------

# (name in the file, unit in the file, our column)
_DRAINED_LAYOUT = [
    ("eps1", "[%]", "eps_axial_pct"),
    ("epsv", "[%]", "eps_vol_pct"),  # > 0 is contraction, as ours
    ("eps3", "[%]", "eps_radial_pct"),
    ("epsq", "[%]", "eps_q_pct"),
    ("Void ratio", "[%]", "void_ratio"),  # unit says %, values are plain e
    ("q", "[kPa]", "q_kPa"),
    ("p", "[kPa]", "p_kPa"),
    ("eta", "[-]", "stress_ratio"),  # eta = q/p
]
_OEDOMETER_LAYOUT = [
    ("sigma1", "[kPa]", "sigma_axial_kPa"),
    ("eps1", "[%]", "eps_axial_pct"),
    ("Void ratio", "[-]", "void_ratio"),
]
_PROGRAMME_FIELDS = ["test_id", "sigma_r0_kPa", "sigma_v0_kPa", "e_0", "Dr_0_pct"]


def kfsdb_dir() -> Path:
    """Directory of the KFSDB files bundled with the project (``data/kfsdb``)."""
    return Path(__file__).resolve().parents[1] / "data" / "kfsdb"


def _read_dat(
    path: Path, layout: list[tuple[str, str, str]]
) -> tuple[dict[str, np.ndarray], list[int]]:
    """Read a KFSDB whitespace table (names line, units line, rows).

    Returns our columns and the file line number of each row.
    """
    lines = _read_lines(path)
    where = str(path)
    names = [n for n, _, _ in layout]
    units = [u for _, u, _ in layout]
    if len(lines) < 2 or lines[0].split()[:2] != names[:2] or lines[1].split() != units:
        got = " / ".join(line.strip() for line in lines[:2]) or "nothing"
        raise DataError(
            f"{where}: unexpected header {got!r}; allowed: a names line starting "
            f"{' '.join(names[:2])} and the units line {' '.join(units)}"
        )
    rows, line_nos = [], []
    for lineno, raw in enumerate(lines[2:], start=3):
        fields = raw.split()
        if not fields:
            continue
        if len(fields) != len(layout):
            raise DataError(
                f"{_ragged(where, lineno, len(fields))}; "
                f"{len(layout)} are required ({' '.join(names)})"
            )
        rows.append([_to_float(f, where, lineno, n) for f, n in zip(fields, names, strict=True)])
        line_nos.append(lineno)
    if not rows:
        raise DataError(f"{where}: no data rows; at least one is required")
    table = np.array(rows, dtype=np.float64)
    for j, name in enumerate(names):
        _check_finite(table[:, j], name, where, _line_labels(line_nos))
    return {col: table[:, j] for j, (_, _, col) in enumerate(layout)}, line_nos


def _strictly_increasing_mask(values: np.ndarray) -> np.ndarray:
    """Keep the first row and each row strictly above all rows before it."""
    keep = np.ones(values.shape, dtype=bool)
    keep[1:] = values[1:] > np.maximum.accumulate(values)[:-1]
    return keep


def read_kfsdb_programme(path: str | os.PathLike | None = None) -> list[dict]:
    """Read the KFSDB test programme (initial states of the drained tests).

    Parameters
    ----------
    path : path-like, optional
        ``test_programme.csv``; default the bundled one.

    Returns
    -------
    list of dict
        One dict per test, in file order, with ``test_id`` (str) and the
        floats ``sigma_r0_kPa``, ``sigma_v0_kPa`` (radial/vertical stress at
        the start of shearing, kPa), ``e_0`` (-) and ``Dr_0_pct`` (%).

    Raises
    ------
    DataError
        If the file is unreadable, a field is missing, non-numeric or not
        finite, or a test id repeats.
    """
    path = kfsdb_dir() / "test_programme.csv" if path is None else Path(path)
    where = str(path)
    header: list[str] | None = None
    entries: dict[str, dict] = {}
    for lineno, raw in enumerate(_read_lines(path), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f.strip() for f in line.split(",")]
        if header is None:
            missing = [f for f in _PROGRAMME_FIELDS if f not in fields]
            if missing:
                raise DataError(
                    f"{where}: line {lineno}: missing field(s) {', '.join(missing)}; "
                    f"required: {', '.join(_PROGRAMME_FIELDS)}"
                )
            header = fields
            continue
        if len(fields) != len(header):
            raise DataError(
                f"{_ragged(where, lineno, len(fields))}; "
                f"the header has {_count(len(header), 'field')}"
            )
        row = dict(zip(header, fields, strict=True))
        entry: dict = {"test_id": row["test_id"]}
        for key in _PROGRAMME_FIELDS[1:]:
            value = _to_float(row[key], where, lineno, key)
            if not math.isfinite(value):
                raise DataError(
                    f"{where}: line {lineno}, field {key!r}: {row[key]!r} is not "
                    "allowed; values must be finite"
                )
            entry[key] = value
        if entry["test_id"] in entries:
            raise DataError(
                f"{where}: line {lineno}: test_id {entry['test_id']!r} repeats; "
                "each test is allowed once"
            )
        entries[entry["test_id"]] = entry
    if not entries:
        raise DataError(f"{where}: no programme rows; at least one is required")
    return list(entries.values())


def read_kfsdb_drained(
    path: str | os.PathLike,
    *,
    clean: bool = True,
    programme: str | os.PathLike | None = None,
) -> LabTest:
    """Read a KFSDB drained triaxial compression test (``TMD*.dat``).

    Parameters
    ----------
    path : path-like
        The ``.dat`` file; its stem is the test id.
    clean : bool, default True
        If True, drop every row whose axial strain is not strictly greater
        than all rows before it (noise, reversals, repeated rows); their
        number is ``meta['rows_dropped']``. The file is never edited. If
        False, such a row raises :class:`DataError`.
    programme : path-like, optional
        ``test_programme.csv`` with the initial state; default
        ``test_programme.csv`` in the parent of the file's directory.

    Returns
    -------
    LabTest
        Columns ``eps_axial_pct, eps_vol_pct, eps_radial_pct, eps_q_pct``
        (%, compression positive), ``void_ratio`` (-), ``q_kPa, p_kPa``
        (kPa) and ``stress_ratio`` (q/p, -). Meta: ``test_id``, ``e0`` (-),
        ``p0_kpa`` (confining stress sigma_r0, kPa, the p0 of the isotropic
        start), ``sigma_v0_kpa`` (kPa), ``Dr0_pct`` (%), ``source``
        (citation), ``file`` and ``rows_dropped``.

    Raises
    ------
    DataError
        If the file or its programme entry is missing or malformed, or (with
        ``clean=False``) the axial strain is not strictly increasing.
    """
    path = Path(path)
    test_id = path.stem
    columns, line_nos = _read_dat(path, _DRAINED_LAYOUT)

    prog = Path(programme) if programme else path.parent.parent / "test_programme.csv"
    by_id = {e["test_id"]: e for e in read_kfsdb_programme(prog)}
    if test_id not in by_id:
        raise DataError(
            f"{prog}: no entry for test_id {test_id!r} (from {path.name}); "
            f"present: {', '.join(by_id)}"
        )
    entry = by_id[test_id]

    strain = columns[STRAIN]
    if clean:
        keep = _strictly_increasing_mask(strain)
        columns = {k: v[keep] for k, v in columns.items()}
    else:
        keep = np.ones(strain.shape, dtype=bool)
        _check_monotone(strain, "eps1", str(path), _line_labels(line_nos), decreasing_ok=False)

    meta = {
        "test_id": test_id,
        "e0": entry["e_0"],
        "p0_kpa": entry["sigma_r0_kPa"],
        "sigma_v0_kpa": entry["sigma_v0_kPa"],
        "Dr0_pct": entry["Dr_0_pct"],
        "source": KFSDB_CITATION,
        "file": path.name,
        "rows_dropped": int((~keep).sum()),
    }
    return LabTest(test_id, columns, meta)


def read_kfsdb_oedometer(path: str | os.PathLike) -> tuple[LabTest, LabTest | None]:
    """Read a KFSDB oedometer test (``OE*.dat``) as loading and unloading branches.

    The file holds loading to the peak stress, unloading and (in the KFSDB
    files) reloading. Loading is the rows up to the first peak-stress row and
    the rows held at the peak stress after it for as long as their axial strain
    grows (creep under the largest load); unloading starts at the last row of
    that peak (the turning point is recorded twice; a repeat whose strain does
    not grow is in the unloading only) and ends at the first minimum-stress row
    after it. Later rows (reloading) are not returned; their number is
    ``meta['rows_not_returned']`` of the unloading branch.

    Parameters
    ----------
    path : path-like
        The ``.dat`` file (``sigma1[kPa] eps1[%] e[-]``).

    Returns
    -------
    loading : LabTest
        Columns ``sigma_axial_kPa`` (kPa), ``eps_axial_pct`` (%, strictly
        increasing abscissa) and ``void_ratio`` (-); ``meta['branch']`` is
        ``'loading'``.
    unloading : LabTest or None
        The same columns with ``meta['abscissa'] = 'sigma_axial_kPa'``
        (strictly decreasing) and ``meta['branch'] = 'unloading'``; None if
        the file has no unloading.

    Raises
    ------
    DataError
        If the file is malformed or a branch is not strictly monotone in its
        abscissa.
    """
    path = Path(path)
    columns, line_nos = _read_dat(path, _OEDOMETER_LAYOUT)
    sigma = columns["sigma_axial_kPa"]
    peak = int(np.argmax(sigma))
    turn = peak
    while turn + 1 < len(sigma) and sigma[turn + 1] == sigma[peak]:
        turn += 1
    # readings held at the peak stress whose strain grows (creep) are the loading's
    top, strain = peak, columns[STRAIN]
    while top < turn and strain[top + 1] > strain[top]:
        top += 1
    end = turn + int(np.argmin(sigma[turn:]))
    base = {
        "test_id": path.stem,
        "e0": float(columns["void_ratio"][0]),
        "source": KFSDB_CITATION,
        "file": path.name,
    }

    def branch(lo: int, hi: int, **extra: object) -> LabTest:
        cols = {k: v[lo:hi] for k, v in columns.items()}
        meta = {**base, **extra}
        _check_columns(
            cols,
            meta.get("abscissa", STRAIN),
            f"{path} ({meta['branch']} branch)",
            _line_labels(line_nos[lo:hi]),
        )
        return LabTest(path.stem, cols, meta)

    loading = branch(0, top + 1, branch="loading")
    if end == turn:
        return loading, None
    unloading = branch(
        turn,
        end + 1,
        branch="unloading",
        abscissa="sigma_axial_kPa",
        rows_not_returned=len(sigma) - end - 1,
    )
    return loading, unloading


def load_kfsdb_drained(
    test_ids: Iterable[str] | None = None, *, clean: bool = True
) -> dict[str, LabTest]:
    """Load drained triaxial tests bundled in :func:`kfsdb_dir`.

    Parameters
    ----------
    test_ids : iterable of str, optional
        Tests to load, e.g. ``["TMD1", "TMD21"]``; default all tests of the
        programme, in programme order.
    clean : bool, default True
        Passed to :func:`read_kfsdb_drained`.

    Returns
    -------
    dict[str, LabTest]
        Tests by id, in the requested order.

    Raises
    ------
    DataError
        If ``test_ids`` is a string or not iterable (give a list, e.g. ``["TMD1"]``), or
        a requested id is not in the programme or is requested twice.
    """
    root = kfsdb_dir()
    programme = root / "test_programme.csv"
    known = [e["test_id"] for e in read_kfsdb_programme(programme)]
    allowed = f"allowed: a list of ids of {', '.join(known)}, such as ['{known[0]}']"
    if isinstance(test_ids, (str, bytes)) or not (
        test_ids is None or isinstance(test_ids, Iterable)
    ):
        # (a string is iterable: 'TMD1' was read as the ids 'T', 'M', 'D', '1')
        raise DataError(f"test_ids = {test_ids!r} is not allowed; {allowed}")
    ids = known if test_ids is None else list(test_ids)
    for i, tid in enumerate(ids):
        if tid not in known:
            raise DataError(f"{programme}: unknown test_id {tid!r}; allowed: {', '.join(known)}")
        if tid in ids[:i]:
            raise DataError(
                f"test_ids: {tid!r} is requested twice (positions {ids.index(tid) + 1} and "
                f"{i + 1}); each test is allowed once"
            )
    return {tid: read_kfsdb_drained(root / "drained" / f"{tid}.dat", clean=clean) for tid in ids}
