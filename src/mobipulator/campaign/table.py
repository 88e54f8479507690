"""The results table: one row per (scenario, run, mode), Parquet or CSV, written atomically.

The whole table is rewritten into a temporary file next to the output and renamed over it
(:func:`mobipulator.atomic.atomic_path`: fsync, then ``os.replace``, atomic on POSIX), at most
every ``flush_interval`` seconds while runs finish and once at the end: a campaign killed at any
moment leaves the previous complete table, never a torn one. Rows are kept sorted by (scenario
index, run, mode), so the file does not depend on the order runs finished in. Every row carries
the spec's fingerprint (``spec_hash``): re-running a campaign on its own output resumes it, and
a file written for another spec is refused.

pyarrow is an optional dependency (``pip install 'mobipulator[campaign]'``).
"""

from __future__ import annotations

import glob
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from mobipulator.atomic import atomic_path, check_output_file
from mobipulator.campaign.run import (
    KEY_COLUMNS,
    RESULT_COLUMNS,
    parameter_columns,
    parameter_is_text,
)
from mobipulator.campaign.spec import MODES, CampaignSpec
from mobipulator.errors import InvalidValueError, MissingDependencyError
from mobipulator.inputs import check_input_file, read_bytes

SUFFIXES = {".parquet": "parquet", ".pq": "parquet", ".csv": "csv"}


def _pa() -> Any:
    try:
        import pyarrow
    except ImportError:
        raise MissingDependencyError(
            "the results table needs pyarrow: pip install 'mobipulator[campaign]'"
        ) from None
    return pyarrow


def table_format(path: str | Path, field: str = "-o") -> str:
    """``parquet`` or ``csv`` from the file name's suffix; anything else is refused."""
    fmt = SUFFIXES.get(Path(path).suffix.lower())
    if fmt is None:
        raise InvalidValueError(field, str(path), f"a file name ending in {', '.join(SUFFIXES)}")
    return fmt


def schema(spec: CampaignSpec) -> Any:
    """The table's pyarrow schema: key columns, parameter columns, result columns, spec_hash."""
    pa = _pa()
    kinds = {"text": pa.string(), "int": pa.int64(), "float": pa.float64()}
    fields = [pa.field(n, kinds[k]) for n, k in KEY_COLUMNS]
    for d in spec.vary:
        t = pa.string() if parameter_is_text(d) else pa.float64()
        fields += [pa.field(c, t) for c in parameter_columns(d)]
    fields += [pa.field(n, kinds[k]) for n, k in RESULT_COLUMNS]
    fields.append(pa.field("spec_hash", pa.string()))
    return pa.schema(fields, metadata={"campaign": spec.name, "spec_hash": spec.fingerprint()})


#: Largest results table read [bytes] (a million rows of Parquet is about 100 MB).
MAX_TABLE_BYTES = 2 << 30


def load(path: str | Path) -> Any:
    """Read a results table (Parquet or CSV by suffix) as a ``pyarrow.Table``.

    The file goes through :func:`mobipulator.inputs.check_input_file` (a regular file of at
    most :data:`MAX_TABLE_BYTES`: no FIFO, no device) and the table must have the columns of
    a campaign's results (:func:`check_table`): a PNG named ``.csv`` or a Parquet file of
    something else is bad input naming the file, never a traceback.
    ``.to_pandas()`` on the result gives a DataFrame when pandas is installed.
    """
    p = Path(path)
    fmt = table_format(p, "path")
    pa = _pa()
    if not p.exists():
        raise InvalidValueError("path", str(p), "an existing results file")
    check_input_file(p, "results table", max_bytes=MAX_TABLE_BYTES, field="path")
    accepted = f"a campaign results table ({'Parquet' if fmt == 'parquet' else 'CSV'})"
    try:
        if fmt == "parquet":
            import pyarrow.parquet as pq

            table = pq.read_table(p)
        else:
            import pyarrow.csv as pcsv

            # Text columns are read as text, never guessed as numbers or nulls; numbers are
            # inferred (a float column that is all null reads as null: cast by the caller).
            head = read_bytes(p, "results table", max_bytes=MAX_TABLE_BYTES, field="path")
            first = head.split(b"\n", 1)[0]
            try:
                header = first.decode("utf-8-sig").split(",")
            except UnicodeDecodeError:
                raise InvalidValueError(
                    "path", str(p), f"{accepted} (the first line is not UTF-8 text)"
                ) from None
            text = {n for n, k in (*KEY_COLUMNS, *RESULT_COLUMNS) if k == "text"} | {"spec_hash"}
            types = {n.strip('"'): pa.string() for n in header if n.strip('"') in text}
            opts = pcsv.ConvertOptions(column_types=types, strings_can_be_null=False)
            table = pcsv.read_csv(p, convert_options=opts)
    except (OSError, pa.ArrowException) as exc:
        reason = str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__
        raise InvalidValueError("path", str(p), f"{accepted} ({reason})") from None
    check_table(table, str(p))
    return table


def check_table(table: Any, source: str) -> None:
    """Refuse a table without a campaign's key and result columns, or with cells of the wrong
    kind (``run = abc``, a mode that is not one of :data:`MODES`), naming the column."""
    pa = _pa()
    import pyarrow.compute as pc

    names = set(table.schema.names)
    missing = [n for n, _ in (*KEY_COLUMNS, *RESULT_COLUMNS) if n not in names]
    if missing:
        raise InvalidValueError(
            "path",
            source,
            f"a campaign results table (it has no column {missing[0]!r}"
            + (f" and {len(missing) - 1} more" if len(missing) > 1 else "")
            + ")",
        )
    for name, kind in (*KEY_COLUMNS, *RESULT_COLUMNS):
        t = table.schema.field(name).type
        ok = {
            "text": pa.types.is_string(t) or pa.types.is_large_string(t) or pa.types.is_null(t),
            "int": pa.types.is_integer(t) or pa.types.is_null(t),
            "float": pa.types.is_floating(t) or pa.types.is_integer(t) or pa.types.is_null(t),
        }[kind]
        if not ok:
            raise InvalidValueError(
                f"{source}: column {name}",
                str(t),
                f"{'text' if kind == 'text' else 'numbers'} in every row",
            )
    for name in ("scenario_index", "run"):
        col = table.column(name)
        if col.null_count or (table.num_rows and pc.min(col).as_py() < 0):
            raise InvalidValueError(
                f"{source}: column {name}", "a negative or empty cell", "integers >= 0"
            )
    modes = set(table.column("mode").to_pylist())
    bad = sorted(str(m) for m in modes - set(MODES))
    if bad:
        raise InvalidValueError(f"{source}: column mode", bad[0], f"one of {list(MODES)}")


class ResultsWriter:
    """Keeps the campaign's rows and writes the table atomically.

    Args:
        path: the output file (.parquet, .pq or .csv).
        spec: the campaign; its fingerprint is checked against an existing file's.
        force: start over when the existing file was written for another spec.
        flush_interval: [s] the shortest time between two writes while runs finish.
    """

    def __init__(
        self,
        path: str | Path,
        spec: CampaignSpec,
        *,
        force: bool = False,
        flush_interval: float = 1.0,
    ) -> None:
        self.path = Path(path)
        self.format = table_format(self.path)
        self.spec = spec
        self.schema = schema(spec)
        self.flush_interval = float(flush_interval)
        self.rows: dict[tuple[int, int, str], dict[str, Any]] = {}
        self.resumed = 0
        self._dirty = False
        self._last_flush = time.monotonic()
        check_output_file(self.path, "-o")
        # A temporary file left by a campaign killed (kill -9) while it wrote the table.
        name, suffix = self.path.name[:40], self.path.suffix
        for stale in self.path.parent.glob(f".{glob.escape(name)}.*.tmp{suffix}"):
            stale.unlink(missing_ok=True)
        if self.path.exists():
            self._resume(force)

    def _resume(self, force: bool) -> None:
        old = load(self.path)
        want = self.spec.fingerprint()
        hashes = set(old.column("spec_hash").to_pylist()) if "spec_hash" in old.schema.names else {}
        if hashes != {want} and old.num_rows:
            if force:
                return
            got = ", ".join(sorted(str(h) for h in hashes)) or "none"
            raise InvalidValueError(
                "-o",
                str(self.path),
                f"the results of this same spec to resume (the file has spec_hash {got}, this "
                f"spec is {want}); give --force to discard them and start over, or another -o",
            )
        if old.schema.names != self.schema.names:
            if force:
                return
            raise InvalidValueError(
                "-o", str(self.path), "a results table with this spec's columns (use --force)"
            )
        pa = _pa()
        try:
            table = old.cast(self.schema)
        except pa.ArrowException as exc:
            raise InvalidValueError(
                "-o", str(self.path), f"a results table of this spec ({exc})"
            ) from None
        labels = [sc.label for sc in self.spec.scenarios]
        for n, row in enumerate(table.to_pylist()):
            self._check_row(n, row, labels)
            self.rows[(row["scenario_index"], row["run"], row["mode"])] = row
        self.resumed = len(self.rows)

    def _check_row(self, n: int, row: dict[str, Any], labels: list[str]) -> None:
        """A resumed row must be one of this spec's tasks: a hand-edited ``run = 999999`` or
        ``mode = bogus`` would be kept as a result and counted ("4/2 rows")."""
        i, run, mode = row["scenario_index"], row["run"], row["mode"]
        where = f"{self.path}: row {n + 2 if self.format == 'csv' else n}"
        if not (isinstance(i, int) and 0 <= i < len(labels)) or row["scenario"] != labels[i]:
            raise InvalidValueError(
                f"{where} scenario_index",
                i,
                f"0..{len(labels) - 1} with its scenario's label (or --force to start over)",
            )
        if not (isinstance(run, int) and 0 <= run < self.spec.runs):
            raise InvalidValueError(
                f"{where} run", run, f"0..{self.spec.runs - 1} (or --force to start over)"
            )
        if mode not in self.spec.modes:
            raise InvalidValueError(
                f"{where} mode", mode, f"one of {list(self.spec.modes)} (or --force)"
            )

    def done(self, scenario_index: int, run: int, mode: str) -> bool:
        return (scenario_index, run, mode) in self.rows

    def add(self, rows: Iterable[dict[str, Any]]) -> None:
        """Record finished rows; write the table if ``flush_interval`` has passed."""
        h = self.spec.fingerprint()
        for row in rows:
            r = dict(row)
            r["spec_hash"] = h
            self.rows[(r["scenario_index"], r["run"], r["mode"])] = r
            self._dirty = True
        if time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def table(self) -> Any:
        """The rows as a ``pyarrow.Table`` in (scenario index, run, mode) order."""
        pa = _pa()
        order = {m: i for i, m in enumerate(MODES)}
        keys = sorted(self.rows, key=lambda k: (k[0], k[1], order.get(k[2], len(order))))
        names = self.schema.names
        cols = {n: [self.rows[k].get(n) for k in keys] for n in names}
        return pa.table(cols, schema=self.schema)

    def flush(self) -> None:
        """Write the table atomically (temporary file in the same folder, then rename)."""
        self._last_flush = time.monotonic()
        if not self._dirty and self.path.exists():
            return
        table = self.table()
        # after_stop: on Ctrl-C or SIGTERM the rows finished so far are the campaign's result.
        with atomic_path(self.path, after_stop=True) as tmp:
            if self.format == "parquet":
                import pyarrow.parquet as pq

                pq.write_table(table, tmp)
            else:
                import pyarrow.csv as pcsv

                pcsv.write_csv(table, tmp)
        self._dirty = False
