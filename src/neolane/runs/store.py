"""The result store: a DuckDB file with one row per finished run.

Rows are written in one INSERT statement (one transaction) per batch, keyed by the run key
(PRIMARY KEY), so an interrupted sweep (even ``kill -9``) leaves only whole batches, never
partial or duplicate rows, and rerunning the same sweep skips every finished run.

Safety of what the user has:

- Only a neolane store is ever opened: a file that is not a DuckDB database (by its header,
  read before DuckDB sees the file: a CSV, an SQLite or Parquet file), a DuckDB database
  without the ``runs`` table, or one whose ``runs`` table has other columns is refused
  with :class:`NotAStore` and left byte-identical. Reading opens the file read-only;
  a user's SQL (``neolane results query``) runs only as one SELECT statement.
- A new store is created under a temporary name and renamed when its table exists, so a
  store path never holds a half-created database.
- DuckDB's extension auto-install and auto-load are off (no network access, no extension
  opening foreign formats), and so is its progress bar (no output of its own).
- No connection is held between operations: a sweep opens the file for each batch commit
  and closes it at once, so other processes can read the store (``neolane results
  export``) while it runs. Connections wait while another process holds the file's lock
  (a commit, a reader); the write-ahead log is kept between commits (up to WAL_LIMIT) and
  checkpointed into the database when the sweep ends.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from neolane.errors import OutputError, StoreError, one_line
from neolane.runs.grid import UNKEYED_AT_DEFAULT
from neolane.metrics import CLASS_NAMES, metric_names
from neolane.settings import BY_KEY, SPEC_SETTINGS, ParamError

SQL_TYPES = {float: "DOUBLE", int: "BIGINT", bool: "BOOLEAN", str: "VARCHAR", tuple: "VARCHAR"}
"""The SQL type of a setting's column by its type (a list setting: its JSON text)."""
LABEL_COLUMNS = (("scenario", "VARCHAR"), ("incident", "VARCHAR"), ("model", "VARCHAR"),
                 ("preset", "VARCHAR"))
"""What a run was made from: its scenario, incident kind and named CAV model."""
DUCKDB_CONFIG = {"autoinstall_known_extensions": False, "autoload_known_extensions": False}
READ_WAIT = 60.0
"""Seconds a reader waits for another process's lock (a sweep's commit) to go."""
WRITE_WAIT = 600.0
"""Seconds a sweep's commit waits for readers holding the file to finish."""
WAL_LIMIT = "1MB"
"""Write-ahead log size past which a commit checkpoints (each open replays the log)."""


class NotAStore(StoreError, ParamError):
    """The file given as a store is not a neolane store (it is left unchanged)."""


def setting_columns() -> list[tuple[str, str]]:
    """(column, SQL type) of every setting of a RunSpec (settings.schema: Setting.column)."""
    return [(s.column, SQL_TYPES[s.type]) for s in SPEC_SETTINGS]


def _columns() -> list[tuple[str, str]]:
    cols = [("key", "VARCHAR PRIMARY KEY"), ("seed", "BIGINT"), *LABEL_COLUMNS,
            *setting_columns(), ("spec", "VARCHAR"), ("version", "VARCHAR"),
            ("engine", "VARCHAR"), ("wall_time", "DOUBLE")]
    return cols + [(m, "DOUBLE") for m in metric_names()]


COLUMNS = _columns()
COLUMN_NAMES = [c for c, _ in COLUMNS]
ADDED_SETTINGS = {BY_KEY[f"{section}.{name}"].column: BY_KEY[f"{section}.{name}"].stored(value)
                  for section, name, value in UNKEYED_AT_DEFAULT}
"""Columns of settings added after stores were first written -> the value the runs of an
older store ran with (runs.grid.UNKEYED_AT_DEFAULT: a follower's resolved default, e.g.
detection.latency 0 s of the profile ideal): such a store gets them (Store._add_columns)."""
ADDED_METRICS = {f"{m}_{c}": (math.nan if m == "onramp_stop_rate" else 0.0)
                 for m in ("onramp_entered", "onramp_stops", "onramp_stop_rate",
                           "closure_stops", "end_wait_time") for c in CLASS_NAMES}
"""Columns of metrics added after stores were first written -> their value in the runs
of an older store (all on the paper's road: no on-ramp, no closure)."""
ADDED_COLUMNS = {**ADDED_SETTINGS, **ADDED_METRICS}
EXPORT_SUFFIXES = (".csv", ".parquet")


def _literal(value) -> str:
    """An SQL literal of a number, bool, string or None (NULL; NaN as the string DuckDB
    casts)."""
    if value is None:
        return "NULL"
    if isinstance(value, float) and math.isnan(value):
        return "'NaN'"
    return repr(value)


def _quoted(name: str) -> str:
    """An SQL identifier in double quotes."""
    return '"' + name.replace('"', '""') + '"'


def file_kind(path: Path) -> str | None:
    """None when ``path`` starts like a DuckDB database, else what it looks like (for the
    message). Reads the first bytes only."""
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except IsADirectoryError:
        return "a directory"
    except OSError as e:
        raise StoreError(f"store: cannot read {path}: {e.strerror}") from None
    if len(head) >= 12 and head[8:12] == b"DUCK":
        return None
    if not head:
        return "an empty file"
    if head.startswith(b"SQLite format 3\0"):
        return "an SQLite database"
    if head.startswith(b"PAR1"):
        return "a Parquet file"
    return "not a DuckDB database (a text or other file)" if len(head) >= 12 \
        else "too short to be a DuckDB database"


class Store:
    """A neolane result file. ``create``: make a new store when ``path`` does not exist
    (else NotAStore); a store opened with ``create`` is one to add runs to, and one written
    before a setting or metric of ADDED_COLUMNS existed gets its column
    (Store._add_columns), while a reader (``create=False``) leaves the file as it is and sees the column through a
    view. ``verify``: read every stored value once (a damaged file is refused before
    anything is added to it). Use as a context manager: leaving it checkpoints what was
    written into the database file."""

    def __init__(self, path: str | Path, create: bool = True, verify: bool = False):
        self.path = Path(path)
        self._written = False
        self._missing: list[str] = []
        if not self.path.exists():
            if not create:
                raise NotAStore(f"store: file not found: {self.path}")
            self._create()
        kind = file_kind(self.path)
        if kind is not None:
            raise NotAStore(f"store: {self.path} is {kind}, not a neolane store "
                            "(left unchanged)")
        with self._connect(read_only=True) as con:
            missing = self._check_table(con)
        if missing and create:
            self._add_columns(missing)
        else:
            self._missing = missing
        with self._connect(read_only=True) as con:
            if verify:
                self._run(con, "SELECT count(*), bit_xor(hash(COLUMNS(*))) FROM runs")

    # -- connections ---------------------------------------------------------------------

    def _create(self) -> None:
        """A new store under a temporary name, renamed into place with its table."""
        import duckdb

        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise StoreError(f"store: cannot create {self.path.parent}: {e.strerror}") from None
        tmp = self.path.with_name(f".{self.path.name}.creating-{os.getpid()}")
        for p in (tmp, Path(f"{tmp}.wal")):
            p.unlink(missing_ok=True)
        try:
            con = duckdb.connect(str(tmp), config=DUCKDB_CONFIG)
            try:
                cols = ", ".join(f'"{c}" {t}' for c, t in COLUMNS)
                con.execute(f"CREATE TABLE runs ({cols})")
            finally:
                con.close()
            try:
                os.link(tmp, self.path)  # never replaces a store created meanwhile
            except FileExistsError:
                pass
            except OSError:
                if not self.path.exists():
                    os.replace(tmp, self.path)
        except duckdb.Error as e:
            raise StoreError(f"store: cannot create {self.path}: {one_line(e)}") from None
        except OSError as e:
            raise StoreError(f"store: cannot create {self.path}: {e.strerror}") from None
        finally:
            for p in (tmp, Path(f"{tmp}.wal")):
                p.unlink(missing_ok=True)

    @contextlib.contextmanager
    def _connect(self, read_only: bool):
        """A connection for one operation; waits while another process holds the lock."""
        import duckdb

        deadline = time.monotonic() + (READ_WAIT if read_only else WRITE_WAIT)
        delay = 0.005
        while True:
            try:
                con = duckdb.connect(str(self.path), read_only=read_only, config=DUCKDB_CONFIG)
                break
            except duckdb.Error as e:
                locked = "could not set lock" in str(e).lower()
                if locked and time.monotonic() < deadline:
                    time.sleep(delay)
                    delay = min(2 * delay, 0.2)
                    continue
                if locked:
                    raise StoreError(f"store: {self.path} stays locked by another process: "
                                     f"{one_line(e)}") from None
                raise StoreError(f"store: cannot open {self.path}: {one_line(e)}") from None
        try:
            con.execute("SET enable_progress_bar = false")
            if read_only and self._missing:  # a reader of an older store (see Store)
                table = f"{_quoted(self._catalog(con))}.main.runs"
                self._run(con, f"CREATE TEMP VIEW runs AS SELECT "
                               f"{self._select(self._missing)} FROM {table}")
            if not read_only:
                # the log is replayed by the next connection (kept small: checkpointed
                # into the file past WAL_LIMIT, and when the Store closes)
                con.execute("PRAGMA disable_checkpoint_on_shutdown")
                con.execute(f"SET checkpoint_threshold = '{WAL_LIMIT}'")
            yield con
        except (RuntimeError, duckdb.InterruptException) as e:
            if "interrupt" in str(e).lower():  # DuckDB's own Ctrl-C: nothing committed
                raise KeyboardInterrupt from None
            raise
        finally:
            con.close()

    def _run(self, con, sql: str, *params):
        """Execute on ``con``; DuckDB's errors as StoreError naming the store."""
        import duckdb

        try:
            return con.execute(sql, *params)
        except duckdb.InterruptException:
            raise
        except duckdb.Error as e:
            raise StoreError(f"store: cannot read {self.path} (damaged?): {one_line(e)}"
                             ) from None

    def _check_table(self, con) -> list[str]:
        """The columns of settings and metrics added since the store was written
        (ADDED_COLUMNS), which :meth:`_add_columns` adds; NotAStore for any other
        difference."""
        tables = {t for (t,) in self._run(
            con, "SELECT table_name FROM information_schema.tables").fetchall()}
        if "runs" not in tables:
            raise NotAStore(f"store: {self.path} is a DuckDB database without a neolane "
                            "runs table, not a neolane store (left unchanged)")
        found = [d[0] for d in self._run(con, "SELECT * FROM runs LIMIT 0").description]
        missing = [c for c in ADDED_COLUMNS if c not in found]
        if found == [c for c in COLUMN_NAMES if c not in missing]:
            return missing
        if found != COLUMN_NAMES:
            if found[:2] == ["key", "seed"]:
                raise NotAStore(f"store: {self.path} was written with other columns (another "
                                "neolane version); use a new --out folder")
            raise NotAStore(f"store: {self.path} has a runs table that is not a neolane "
                            "store's (left unchanged)")

    def _add_columns(self, missing: list[str]) -> None:
        """Rebuild the runs table with the columns of COLUMNS in order, the ``missing``
        ones filled with their ADDED_COLUMNS values (those of the stored runs),
        in one transaction: an interruption leaves the store as it was."""
        cols = ", ".join(f'"{c}" {t}' for c, t in COLUMNS)
        select = self._select(missing)
        with self._connect(read_only=False) as con:
            self._run(con, "BEGIN TRANSACTION")
            self._run(con, f"CREATE TABLE runs_new ({cols})")
            self._run(con, f"INSERT INTO runs_new SELECT {select} FROM runs")
            self._run(con, "DROP TABLE runs")
            self._run(con, "ALTER TABLE runs_new RENAME TO runs")
            self._run(con, "COMMIT")
            self._run(con, "CHECKPOINT")

    @staticmethod
    def _select(missing: list[str]) -> str:
        """The select list of COLUMNS over a runs table without the ``missing`` columns:
        those are their ADDED_COLUMNS values."""
        types = dict(COLUMNS)
        return ", ".join(f'CAST({_literal(ADDED_COLUMNS[c])} AS {types[c]}) AS "{c}"'
                         if c in missing else f'"{c}"' for c in COLUMN_NAMES)

    def _catalog(self, con) -> str:
        return self._run(con, "SELECT current_database()").fetchone()[0]

    def __enter__(self) -> "Store":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Checkpoint what this Store wrote into the database file (no log left beside)."""
        if self._written:
            with self._connect(read_only=False) as con:
                self._run(con, "CHECKPOINT")
            self._written = False

    # -- reading -------------------------------------------------------------------------

    def keys(self) -> set[str]:
        """Keys of every stored run."""
        with self._connect(read_only=True) as con:
            return {k for (k,) in self._run(con, "SELECT key FROM runs").fetchall()}

    def count(self, keys=None) -> int:
        """Number of stored runs (of those whose key is in ``keys``)."""
        with self._connect(read_only=True) as con:
            if keys is None:
                return self._run(con, "SELECT count(*) FROM runs").fetchone()[0]
            with _wanted(con, keys) as where:
                return self._run(con, f"SELECT count(*) FROM runs{where}").fetchone()[0]

    def table(self, keys=None) -> "Table":
        """Columns of the rows (all, or those whose key is in ``keys``), as lists ordered by
        key: a :class:`Table` of the rows stored now, reading a column when first asked."""
        with self._connect(read_only=True) as con, _wanted(con, keys) as where:
            found = [k for (k,) in self._run(
                con, f"SELECT key FROM runs{where} ORDER BY key").fetchall()]
        return Table(self, found)

    def _read(self, keys: list[str], names: list[str], arrays: bool):
        """Columns ``names`` of the rows of ``keys`` (sorted), in key order, in one query:
        lists of values or, with ``arrays``, NumPy arrays (NULL as NaN in numbers, None in
        strings)."""
        select = ", ".join(_quoted(n) for n in names)
        with self._connect(read_only=True) as con, _wanted(con, keys) as where:
            cur = self._run(con, f"SELECT {select} FROM runs{where} ORDER BY key")
            if arrays:
                return {n: _filled(a) for n, a in cur.fetchnumpy().items()}
            rows = cur.fetchall()
        return {n: [r[j] for r in rows] for j, n in enumerate(names)}

    def export(self, out: str | Path, keys=None) -> Path:
        """Write the rows (all, or those whose key is in ``keys``) to ``out`` (.csv or
        .parquet, by DuckDB's own writers), through a temporary file in the same folder:
        an existing ``out`` is replaced only by a complete export."""
        with self._connect(read_only=True) as con, _wanted(con, keys) as where:
            return self._copy(con, f"SELECT * FROM runs{where} ORDER BY key", Path(out))

    def select(self, sql: str, params=()) -> tuple[list[str], list[tuple]]:
        """Column names and rows of one SQL query of this module's callers (read-only)."""
        with self._connect(read_only=True) as con:
            cur = self._run(con, sql, params)
            return [d[0] for d in cur.description], cur.fetchall()

    def query(self, sql: str, out: str | Path | None = None):
        """A user's SQL (one SELECT over the table ``runs``) on a read-only connection:
        (column names, rows), or, with ``out``, its result written to ``out`` (.csv or
        .parquet, as :meth:`export`) and ``out`` returned. ParamError naming DuckDB's
        message when the SQL is not one SELECT or does not run."""
        import duckdb

        select = user_select(sql)
        with self._connect(read_only=True) as con:
            try:
                if out is not None:
                    return self._copy(con, select, Path(out))
                cur = con.execute(select)
                return [d[0] for d in cur.description], cur.fetchall()
            except duckdb.InterruptException:
                raise
            except duckdb.Error as e:
                raise ParamError(f"query: {one_line(e)}") from None

    def _copy(self, con, select: str, out: Path) -> Path:
        """COPY a SELECT to ``out`` through a temporary file beside it."""
        import duckdb

        check_export_path(out, self.path)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
            tmp.write_bytes(b"")
        except OSError as e:
            raise OutputError(f"export: cannot write {out}: {e.strerror}") from None
        fmt = "(HEADER, DELIMITER ',')" if out.suffix == ".csv" else "(FORMAT PARQUET)"
        path = str(tmp).replace("'", "''")
        try:
            try:
                con.execute(f"COPY ({select}) TO '{path}' {fmt}")
            except duckdb.InterruptException:
                raise
            except duckdb.IOException as e:
                if str(tmp) in str(e) or tmp.name in str(e):
                    raise OutputError(f"export: cannot write {out}: {one_line(e)}") from None
                raise StoreError(f"store: cannot read {self.path}: {one_line(e)}") from None
            except duckdb.Error as e:
                raise StoreError(f"store: cannot read {self.path} (damaged?): "
                                 f"{one_line(e)}") from None
            os.replace(tmp, out)
        except OSError as e:
            raise OutputError(f"export: cannot write {out}: {e.strerror}") from None
        finally:
            tmp.unlink(missing_ok=True)
        return out

    # -- writing -------------------------------------------------------------------------

    def insert(self, rows: list[dict]) -> None:
        """Insert whole rows (dicts with every column) in one statement (atomic)."""
        if not rows:
            return
        import duckdb

        batch = {c: _column([r[c] for r in rows], t) for c, t in COLUMNS}
        names = ", ".join(f'"{c}"' for c in COLUMN_NAMES)
        with self._connect(read_only=False) as con:
            con.register("batch", batch)
            try:
                con.execute(f"INSERT INTO runs ({names}) SELECT {names} FROM batch "
                            "ON CONFLICT DO NOTHING")
            except duckdb.InterruptException:
                raise
            except duckdb.Error as e:
                raise StoreError(f"store: cannot write {self.path}: {one_line(e)}") from None
            finally:
                con.unregister("batch")
        self._written = True


class Table(Mapping):
    """Columns of stored rows (column name -> list of values, in key order), read from the
    store when first asked for; every column holds the rows found when the Table was made
    (stored rows never change). :meth:`arrays` reads columns as NumPy arrays in one query;
    ``values()`` and ``items()`` read every column in one query."""

    def __init__(self, store: Store, keys: list[str]):
        self._store = store
        self._keys = keys
        self._lists = {"key": keys}

    def __getitem__(self, name: str) -> list:
        if name not in self._lists:
            if name not in COLUMN_NAMES:
                raise KeyError(name)
            self._load([name])
        return self._lists[name]

    def __iter__(self):
        return iter(COLUMN_NAMES)

    def __contains__(self, name) -> bool:
        return name in COLUMN_NAMES

    def __len__(self) -> int:
        return len(COLUMN_NAMES)

    def values(self):
        self._load(COLUMN_NAMES)
        return super().values()

    def items(self):
        self._load(COLUMN_NAMES)
        return super().items()

    def _load(self, names) -> None:
        missing = [n for n in names if n not in self._lists]
        if missing:
            self._lists.update(self._store._read(self._keys, missing, arrays=False))

    def arrays(self, names) -> dict[str, np.ndarray]:
        """Columns ``names`` as NumPy arrays (NULL: NaN in numbers, None in strings)."""
        return self._store._read(self._keys, list(names), arrays=True)


def _filled(a) -> np.ndarray:
    """A fetched column without its mask: NaN (numbers) or None (strings) where NULL."""
    mask = np.ma.getmaskarray(a)
    out = np.ma.getdata(a)
    if not mask.any():
        return out
    out = out.astype(object if out.dtype == object else np.float64)
    out[mask] = None if out.dtype == object else np.nan
    return out


@contextlib.contextmanager
def _wanted(con, keys):
    """A WHERE clause restricting to ``keys`` (registered as a table), or ''."""
    if keys is None:
        yield ""
        return
    con.register("wanted", {"key": np.array(sorted(keys), dtype=object)})
    try:
        yield " WHERE key IN (SELECT key FROM wanted)"
    finally:
        con.unregister("wanted")


def user_select(sql: str) -> str:
    """``sql`` without its final semicolon when it is exactly one SELECT statement (also
    WITH, DESCRIBE, SHOW); ParamError otherwise (nothing that writes, attaches or sets
    reaches the store's connection)."""
    import duckdb

    try:
        statements = duckdb.extract_statements(sql)
    except duckdb.Error as e:
        raise ParamError(f"query: {one_line(e)}") from None
    if len(statements) != 1 or statements[0].type != duckdb.StatementType.SELECT:
        raise ParamError(f"query: must be one SELECT statement over the table runs, got "
                         f"{len(statements)} statement(s)"
                         + (f" of type {statements[0].type.name}" if len(statements) == 1
                            else ""))
    return statements[0].query.strip().rstrip(";").strip()


def check_export_path(out: Path, store: Path | None = None) -> None:
    """OutputError / ParamError unless ``out`` can take an export: a .csv or .parquet file
    name, not a directory, not the store itself."""
    if out.suffix not in EXPORT_SUFFIXES:
        raise ParamError(f"export: file must end in .csv or .parquet, got {out.name!r}")
    if out.is_dir():
        raise OutputError(f"export: cannot write {out}: it is a directory")
    if store is not None and out.exists() and out.resolve() == Path(store).resolve():
        raise ParamError(f"export: {out} is the store itself")


def _column(values: list, sql_type: str) -> np.ndarray:
    """A NumPy column for DuckDB: floats with NaN for missing (stored as NULL), int64, or
    objects (strings, None)."""
    if sql_type == "DOUBLE":
        return np.array(values, dtype=np.float64)  # None -> NaN
    if sql_type == "BIGINT":
        return np.array(values, dtype=np.int64)
    if sql_type == "BOOLEAN":
        return np.array(values, dtype=np.bool_)
    return np.array(values, dtype=object)


def setting_values(spec) -> dict:
    """{column: value} of every setting of a spec (what was simulated; a list setting as
    its JSON text, Setting.stored)."""
    return {s.column: s.stored(getattr(getattr(spec, s.section), s.name))
            for s in SPEC_SETTINGS}


def spec_columns(run) -> dict:
    """The columns a run's labels and spec give: the same for every seed of a sweep point
    (computed once per point by the executor)."""
    return {"scenario": run.labels["scenario"], "model": run.labels["model"],
            "preset": run.labels["preset"], "incident": run.spec.incident.kind,
            "spec": json.dumps(run.spec.to_dict(), sort_keys=True), **setting_values(run.spec)}


def row(run, metrics: dict, version: str, engine: str, wall_time: float,
        spec_cols: dict | None = None) -> dict:
    """A store row of a finished run; ``spec_cols``: its :func:`spec_columns`, when known."""
    r = {"key": run.key, "seed": run.seed, "version": version, "engine": engine,
         "wall_time": wall_time, **(spec_columns(run) if spec_cols is None else spec_cols)}
    for m in metric_names():
        v = metrics[m]
        r[m] = None if v != v else float(v)  # NaN -> NULL
    return r
