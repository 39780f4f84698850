"""Reading trajectories (``neolane run --trajectories`` output, .csv or .parquet) and their
lane-change log back into column dicts, with DuckDB (no pyarrow needed for Parquet)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from neolane.settings import ParamError

FCD_TYPES = {"time": "DOUBLE", "id": "BIGINT", "lane": "BIGINT", "pos": "DOUBLE",
             "speed": "DOUBLE", "class": "VARCHAR", "route": "VARCHAR"}
"""The FCD columns the viewer reads (accel is not shown) and their SQL types."""
LC_TYPES = {"time": "DOUBLE", "id": "BIGINT", "from": "BIGINT", "to": "BIGINT",
            "pos": "DOUBLE", "reason": "VARCHAR"}
"""The lane-change log columns and their SQL types."""


def read_table(path: str | Path, types: dict, what: str) -> dict:
    """The columns ``types`` of a CSV or Parquet file as numpy arrays; ParamError (one
    line, naming ``what``) for a missing file, a wrong suffix, a missing column or a value
    of the wrong type."""
    import duckdb

    path = Path(path)
    if path.suffix not in (".csv", ".parquet"):
        raise ParamError(f"{what}: file must end in .csv or .parquet, got {path.name!r}")
    if not path.is_file():
        raise ParamError(f"{what}: no such file: {path}")
    con = duckdb.connect()
    try:
        rel = (con.read_csv(str(path), header=True, all_varchar=True) if path.suffix == ".csv"
               else con.read_parquet(str(path)))
        missing = [c for c in types if c not in rel.columns]
        if missing:
            raise ParamError(f"{what}: {path.name} has no column {', '.join(missing)} "
                             f"(expected {','.join(types)})")
        cols = {}
        for name, sql in types.items():
            try:
                cols[name] = rel.select(f'CAST("{name}" AS {sql}) AS v').fetchnumpy()["v"]
            except duckdb.Error:
                raise ParamError(f"{what}: column {name} of {path.name} must hold "
                                 f"{sql.lower()} values") from None
    except duckdb.Error as e:
        raise ParamError(f"{what}: cannot read {path}: {str(e).splitlines()[0]}") from None
    finally:
        con.close()
    for name, values in cols.items():
        if np.ma.isMaskedArray(values) and np.any(values.mask):
            raise ParamError(f"{what}: column {name} of {path.name} has empty values")
        cols[name] = np.asarray(values)
    return cols


def read_trajectories(path: str | Path) -> tuple[dict, dict | None]:
    """FCD columns of ``path`` and the lane changes of ``FILE_lanechanges.SUFFIX`` beside it
    (None when there is no such file); ParamError for a file without rows."""
    from neolane.io import lane_change_path

    fcd = read_table(path, FCD_TYPES, "trajectories")
    if len(fcd["time"]) == 0:
        raise ParamError(f"trajectories: {Path(path).name} has no rows")
    lc_path = lane_change_path(path)
    lc = read_table(lc_path, LC_TYPES, "lane changes") if lc_path.is_file() else None
    return fcd, lc
