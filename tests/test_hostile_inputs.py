"""Hostile inputs (issue 13), table-driven: each case runs ``neolane`` in a fresh folder in
a subprocess and must exit with code 2, print exactly one line on stderr (no traceback),
start with the expected message, leave every file of the folder byte-identical (a refused
command changes nothing the user has) and be refused within seconds (before simulating:
the cases that would simulate ask for hours of runs).

docs/reliability.md is generated from these cases and their outcomes:

    NEOLANE_WRITE_RELIABILITY=1 .venv/bin/python -m pytest tests/test_hostile_inputs.py

and a test fails when it is stale.
"""

from __future__ import annotations

import hashlib
import os
import re
import shlex
import sqlite3
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from neolane.outputs import MAX_RECORDING_BYTES
from neolane.runs.grid import MAX_SWEEP_RUNS
from neolane.settings.run import MAX_SEED, MAX_SEEDS

DOC = Path(__file__).parent.parent / "docs" / "reliability.md"
DIR = object()
"""A file entry that is a directory."""
SLOW = ["--seeds", "100000", "--horizon", "1200"]
"""Options that would simulate for half an hour: a case with them must be refused first."""
SWEEP = 'name = "s"\nruns = 2\n[base]\nscenario = "discretionary"\nhorizon = 5.0\n'
HUGE = "1" + "0" * 400


@dataclass
class Case:
    defect: str
    given: str
    argv: list[str]
    expect: str
    files: dict = field(default_factory=dict)
    close_stdout: bool = False


def _sweep(**fields) -> bytes:
    lines = [f"{k} = {v}" for k, v in fields.items()]
    return ("\n".join(lines) + '\n[base]\nscenario = "discretionary"\nhorizon = 5.0\n').encode()


CASES = [
    # 1, 2: a store must be a neolane store; nothing is written to anything else
    Case("1", "runs.csv: a CSV written by a sweep", ["results", "export", "runs.csv", "--out",
         "runs.csv"], "store: runs.csv is not a DuckDB database", {"runs.csv": "CSV"}),
    Case("1", "runs.csv: a CSV written by a sweep", ["results", "export", "runs.csv", "--out",
         "copy.parquet"], "store: runs.csv is not a DuckDB database", {"runs.csv": "CSV"}),
    Case("1", "o/s.duckdb: a CSV", ["sweep", "s.toml", "--out", "o"],
         "store: o/s.duckdb is not a DuckDB database",
         {"s.toml": SWEEP.encode(), "o/s.duckdb": "CSV"}),
    Case("2", "foreign.duckdb: another program's DuckDB database",
         ["results", "export", "foreign.duckdb", "--out", "f.csv"],
         "store: foreign.duckdb is a DuckDB database without a neolane runs table",
         {"foreign.duckdb": "FOREIGN"}),
    Case("2", "o/s.duckdb: another program's DuckDB database", ["sweep", "s.toml", "--out", "o"],
         "store: o/s.duckdb is a DuckDB database without a neolane runs table",
         {"s.toml": SWEEP.encode(), "o/s.duckdb": "FOREIGN"}),
    Case("2", "old.duckdb: a runs table with other columns",
         ["results", "export", "old.duckdb", "--out", "f.csv"],
         "store: old.duckdb was written with other columns", {"old.duckdb": "OLD"}),
    Case("2", "an empty file", ["results", "export", "empty.duckdb", "--out", "f.csv"],
         "store: empty.duckdb is an empty file", {"empty.duckdb": b""}),
    Case("2", "", ["results", "export", "missing.duckdb", "--out", "f.csv"],
         "store: file not found: missing.duckdb"),
    Case("2", "d/: a directory", ["results", "export", "d", "--out", "f.csv"],
         "store: d is a directory", {"d": DIR}),
    # 5: sweep names
    *[Case("5", f"sweep file with name = {name}", ["sweep", "n.toml", "--out", "o"],
           "name: must be a plain file name", {"n.toml": _sweep(name=name)})
      for name in ('"../../../x"', '""', "5", '".hidden"', '"a/b"', '"x\\u0000y"')],
    # 6: seeds within the noise streams' range
    Case("6", "", ["run", "discretionary", "--seed", str(2 ** 63 - 1), *SLOW],
         "seed: must be an integer in [0, "),
    Case("6", "", ["run", "discretionary", "--seed", str(2 ** 64), *SLOW],
         "seed: must be an integer in [0, "),
    Case("6", "c.toml: seed = 1e20", ["run", "--config", "c.toml"], "seed: must be an integer",
         {"c.toml": b'scenario = "discretionary"\nseed = 1e20\n'}),
    Case("6", "c.toml: seed = 1 followed by 400 zeros", ["run", "--config", "c.toml"],
         "seed: TOML integers must fit in 64 bits",
         {"c.toml": f'scenario = "discretionary"\nseed = {HUGE}\n'.encode()}),
    Case("6", "", ["run", "discretionary", "--set", f"idm.T={HUGE}"],
         "idm.T: TOML integers must fit in 64 bits"),
    Case("6", "sweep file with seed = 2**62", ["sweep", "n.toml", "--out", "o"],
         "seed: must be an integer in [0, ", {"n.toml": _sweep(seed=2 ** 62)}),
    # 7: sizes
    Case("7", "", ["run", "discretionary", "--seeds", "1e8"],
         "seeds: must be an integer in [1, "),
    Case("7", "c.toml: seeds = 1e20", ["run", "--config", "c.toml"], "seeds: must be an integer",
         {"c.toml": b'scenario = "discretionary"\nseeds = 1e20\n'}),
    Case("7", "sweep file with runs = 1e14", ["sweep", "n.toml", "--out", "o"],
         "runs: must be an integer in [1, ", {"n.toml": _sweep(runs="1e14")}),
    Case("7", "sweep file with runs = 100000000000000", ["sweep", "n.toml", "--out", "o"],
         "runs: must be an integer in [1, ", {"n.toml": _sweep(runs=10 ** 14)}),
    Case("7", "sweep file: 10,000 inflows x 1,000 runs", ["sweep", "n.toml", "--out", "o"],
         f"grid: 10,000 points x 1,000 runs is more than {MAX_SWEEP_RUNS:,} runs",
         {"n.toml": _sweep(runs=1000) + b"[grid]\ninflow = [" +
          ", ".join(str(800 + i / 100) for i in range(10_000)).encode() + b"]\n"}),
    Case("7", "", ["reproduce", "--runs", "10000000", "--out", "r"], "runs: must be an integer"),
    # 8: the memory a recording needs, before simulating
    Case("8", "", ["run", "discretionary", "--set", "road.length=1e5", "--horizon", "1e4",
                   "--trajectories", "t.csv"], "trajectories: recording this run needs 44.7 GiB"),
    Case("8", "", ["run", "discretionary", "--record-every", "0.25", "--horizon", "1e5",
                   "--plot", "t.png"], "plot: recording this run needs"),
    # 9: unreadable inputs, outputs that are directories, damaged stores, closed stdout
    Case("9", "bad.toml: not UTF-8", ["run", "--config", "bad.toml"],
         "config: bad.toml is not UTF-8 text", {"bad.toml": b'scenario = "\xff\xfe"\n'}),
    Case("9", "bad.toml: not UTF-8", ["sweep", "bad.toml"], "sweep: bad.toml is not UTF-8 text",
         {"bad.toml": b'name = "\xff"\n'}),
    Case("9", "d.toml/: a directory", ["run", "--config", "d.toml"],
         "config: d.toml is a directory", {"d.toml": DIR}),
    Case("9", "d.toml/: a directory", ["sweep", "d.toml"], "sweep: d.toml is a directory",
         {"d.toml": DIR}),
    Case("9", "t.csv.config.toml/: a directory", ["run", "discretionary", "--trajectories",
         "t.csv", *SLOW], "trajectories: cannot write t.csv.config.toml: it is a directory",
         {"t.csv.config.toml": DIR}),
    Case("9", "t.png.config.toml/: a directory", ["run", "discretionary", "--plot", "t.png",
         *SLOW], "plot: cannot write t.png.config.toml: it is a directory",
         {"t.png.config.toml": DIR}),
    Case("9", "o/s.duckdb: a neolane store with flipped bits", ["sweep", "s.toml", "--out", "o"],
         "store: cannot ", {"s.toml": SWEEP.encode(), "o/s.duckdb": "FLIPPED"}),
    Case("9", "stdout closed by the reader (| head)", ["run", "discretionary", "--horizon", "5",
         "--seeds", "2", "--json"], "output: standard output was closed (broken pipe)",
         close_stdout=True),
    # 10: the cause named; no extension downloaded
    Case("10", "q.duckdb: a neolane store with flipped bits; q.csv: an earlier export",
         ["results", "export", "q.duckdb", "--out", "q.csv"], "store: cannot ",
         {"q.duckdb": "FLIPPED", "q.csv": b"an earlier export\n"}),
    Case("10", "q.duckdb: a neolane store with a flipped bit in its rows; q.csv: an earlier "
         "export", ["results", "export", "q.duckdb", "--out", "q.csv"],
         "store: cannot read q.duckdb (damaged?)",
         {"q.duckdb": "FLIPPED_DATA", "q.csv": b"an earlier export\n"}),
    Case("9", "o/s.duckdb: a neolane store with a flipped bit in its rows",
         ["sweep", "s.toml", "--out", "o"], "store: cannot read o/s.duckdb (damaged?)",
         {"s.toml": SWEEP.encode(), "o/s.duckdb": "FLIPPED_DATA"}),
    Case("10", "x.sqlite: an SQLite database", ["results", "export", "x.sqlite", "--out", "x.csv"],
         "store: x.sqlite is an SQLite database", {"x.sqlite": "SQLITE"}),
    Case("10", "store.duckdb: a neolane store; out/: a directory",
         ["results", "export", "store.duckdb", "--out", "out.csv"],
         "export: cannot write out.csv: it is a directory", {"store.duckdb": "STORE",
                                                             "out.csv": DIR}),
    Case("10", "store.duckdb: a neolane store", ["results", "export", "store.duckdb", "--out",
         "store.txt"], "export: file must end in .csv or .parquet", {"store.duckdb": "STORE"}),
    # 12
    Case("12", "", ["reproduce", "--experiments", ",", "--out", "r"],
         "experiments: name at least one of"),
    Case("12", "", ["reproduce", "--experiments", "params,fig9", "--out", "r"],
         "experiments: must be among"),
    # 13: output paths checked before simulating
    Case("13", "", ["run", "discretionary", "--trajectories", "t.txt", *SLOW],
         "trajectories: file must end in .csv, .parquet"),
    Case("13", "", ["run", "discretionary", "--plot", "t.jpg", *SLOW],
         "plot: file must end in .png, .svg, .pdf"),
    Case("13", "t.csv/: a directory", ["run", "discretionary", "--trajectories", "t.csv",
         *SLOW], "trajectories: cannot write t.csv: it is a directory", {"t.csv": DIR}),
    Case("13", "t_lanechanges.csv/: a directory", ["run", "discretionary", "--trajectories",
         "t.csv", *SLOW], "trajectories: cannot write t_lanechanges.csv: it is a directory",
         {"t_lanechanges.csv": DIR}),
    Case("13", "f: a file", ["run", "discretionary", "--plot", "f/t.png", *SLOW],
         "plot: cannot write f/t.png: f is not a directory", {"f": b"a file\n"}),
    Case("13", "f: a file", ["sweep", "s.toml", "--out", "f"], "out: f is not a directory",
         {"s.toml": SWEEP.encode(), "f": b"a file\n"}),
    Case("13", "f: a file", ["reproduce", "--runs", "1", "--out", "f"],
         "out: f is not a directory", {"f": b"a file\n"}),
    Case("13", "c.toml: trajectories = \"a\\u0000.csv\"", ["run", "--config", "c.toml"],
         "trajectories: file name contains a NUL character",
         {"c.toml": b'scenario = "discretionary"\nseeds = 100000\nhorizon = 1200\n'
                    b'trajectories = "a\\u0000.csv"\n'}),
    Case("13", "", ["run", "discretionary", "--backend", "sumo", "--plot", "t.png"],
         "plot: only with --backend engine"),
    # 15
    Case("15", "", ["run", "discretionary", "--record-every", "1e-9", "--plot", "t.png", *SLOW],
         "record_every: must be a whole number of steps dt = 0.25 s, got 1e-09 s"),
    Case("15", "", ["run", "discretionary", "--record-every", "nan", "--plot", "t.png"],
         "record_every: must be a number in (0, 1e+06]"),
    # issue 25: the reception and the incidents' lifetimes
    *[Case("25", "", ["run", "discretionary", "--set", f"detection.{name}={value}", *SLOW],
           f"detection.{name}: must be a number in {allowed}, or none, got {value}")
      for name, value, allowed in (("latency", "-1", "[0, 600]"), ("latency", "inf", "[0, 600]"),
                                   ("latency", "nan", "[0, 600]"), ("loss", "1.5", "[0, 1]"),
                                   ("loss", "-0.1", "[0, 1]"), ("range", "inf", "(0, 1e+06]"))],
    Case("25", "", ["run", "discretionary", "--set", "incident.start=300", "--set",
                    "incident.end=100", *SLOW],
         "incident.end: must be above incident.start = 300 s, got 100"),
    Case("25", "c.toml: [[incident.extra]] ending before it starts", ["run", "--config", "c.toml"],
         "incident.extra[0].end: must be above its start 300 s, got 100",
         {"c.toml": b'scenario = "discretionary"\nseeds = 100000\n[[incident.extra]]\n'
                    b'kind = "stopped"\nlane = 1\npos = 900.0\nstart = 300.0\nend = 100.0\n'}),
    Case("25", "", ["run", "discretionary", "--set",
                    "incident.extra=[{kind = \"stopped\", lane = 0, pos = 1497.0}]", *SLOW],
         "incident.extra[0].pos: overlaps incident in lane 0 (1500 m and 1497 m are closer than "
         "idm.length = 5 m while both exist)"),
    Case("25", "c.toml: 64 incident vehicles", ["run", "--config", "c.toml"],
         "incident.extra: a run holds at most 63 blockages",
         {"c.toml": b'scenario = "discretionary"\nseeds = 100000\n' + b"".join(
             b'[[incident.extra]]\nkind = "stopped"\nlane = %d\npos = %d.0\n'
             % (i % 3, 10 * (i // 3))
             for i in range(63))}),
    # siblings
    Case("-", "", ["run", "--config", "missing.toml"], "config: file not found: missing.toml"),
    Case("-", "", ["run", "discretionary", "--inflow", "abc"], "argument --inflow: invalid"),
    Case("-", "", ["run", "discretionary", "--seeds", "2.5"], "seeds: must be an integer"),
]


def _fixtures(root: Path) -> dict:
    """Contents of the named fixture files: a real store, its CSV, a store with flipped
    bits, foreign DuckDB and SQLite files, a store of another layout."""
    import duckdb

    from neolane.runs.executor import execute
    from neolane.runs.grid import expand
    from neolane.runs.store import Store

    store = root / "store.duckdb"
    with Store(store) as s:
        execute(expand({"scenario": "discretionary", "horizon": 5.0}, {"inflow": [800, 900]},
                       [0, 1]), s, progress=False)
        s.export(root / "runs.csv")
    data = store.read_bytes()
    flipped = bytearray(data)
    for pos in range(12288, len(flipped), 4096):  # every block after the headers
        flipped[pos + 100] ^= 0x10
    flipped_data = _flip_a_data_block(root, data)
    foreign = root / "foreign.duckdb"
    con = duckdb.connect(str(foreign))
    con.execute("CREATE TABLE t (a INTEGER)")
    con.execute("INSERT INTO t VALUES (1)")
    con.close()
    old = root / "old.duckdb"
    con = duckdb.connect(str(old))
    con.execute("CREATE TABLE runs (key VARCHAR PRIMARY KEY, seed BIGINT)")
    con.close()
    lite = root / "x.sqlite"
    con = sqlite3.connect(lite)
    con.execute("CREATE TABLE t (a INTEGER)")
    con.commit()
    con.close()
    return {"STORE": data, "CSV": (root / "runs.csv").read_bytes(), "FLIPPED": bytes(flipped),
            "FLIPPED_DATA": flipped_data,
            "FOREIGN": foreign.read_bytes(), "OLD": old.read_bytes(),
            "SQLITE": lite.read_bytes()}


def _flip_a_data_block(root: Path, data: bytes) -> bytes:
    """The store with one flipped bit in a block that opening does not read (its data): the
    damage shows only when the rows are read."""
    from neolane.errors import StoreError
    from neolane.runs.store import Store

    for i, pos in enumerate(range(12288 + 100, len(data), 4096)):
        candidate = bytearray(data)
        candidate[pos] ^= 0x10
        path = root / f"probe{i}.duckdb"
        path.write_bytes(candidate)
        try:
            store = Store(path, create=False)
        except StoreError:
            continue
        try:
            store.export(root / f"probe{i}.csv")
        except StoreError:
            return bytes(candidate)
    raise AssertionError("no data block found")


def _snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): ("dir" if p.is_dir() else
                                         hashlib.sha256(p.read_bytes()).hexdigest())
            for p in sorted(folder.rglob("*"))}


@dataclass
class Outcome:
    code: int
    lines: list[str]
    before: dict
    after: dict


def _run_case(case: Case, folder: Path, fixtures: dict) -> Outcome:
    folder.mkdir(parents=True)
    for name, content in case.files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if content is DIR:
            path.mkdir()
        else:
            path.write_bytes(fixtures[content] if isinstance(content, str) else content)
    before = _snapshot(folder)
    env = {k: v for k, v in os.environ.items() if k != "NEOLANE_PROGRESS"}
    proc = subprocess.Popen([sys.executable, "-m", "neolane", *case.argv], cwd=folder, env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    if case.close_stdout:
        proc.stdout.close()
        err = proc.stderr.read()
        proc.wait(timeout=60)
    else:
        _, err = proc.communicate(timeout=60)
    return Outcome(proc.returncode, err.strip().splitlines(), before, _snapshot(folder))


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory) -> list[Outcome]:
    root = tmp_path_factory.mktemp("hostile")
    fixtures = _fixtures(root)
    with ThreadPoolExecutor(4) as pool:
        return list(pool.map(lambda ic: _run_case(ic[1], root / f"case{ic[0]}", fixtures),
                             enumerate(CASES)))


@pytest.mark.parametrize("i", range(len(CASES)),
                         ids=[f"{c.defect}-{'_'.join(c.argv[:3])}" for c in CASES])
def test_hostile_input_is_one_line_exit_2_and_changes_nothing(outcomes, i):
    case, out = CASES[i], outcomes[i]
    assert out.code == 2, out.lines
    assert len(out.lines) == 1, out.lines
    assert out.lines[0].startswith(f"neolane: error: {case.expect}"), out.lines[0]
    assert out.after == out.before  # not a byte changed, nothing created


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _message(line: str) -> str:
    """The message without its prefix; DuckDB's checksums (they vary with the data) elided."""
    return _cell(re.sub(r"checksum \d+", "checksum …", line.removeprefix("neolane: error: ")))


def reliability_page(outcomes: list[Outcome]) -> str:
    """docs/reliability.md from the cases and their outcomes."""
    ok = sum(o.code == 2 and len(o.lines) == 1 and o.after == o.before for o in outcomes)
    lines = [
        "# Reliability: hostile inputs",
        "",
        "Generated by `tests/test_hostile_inputs.py` (`NEOLANE_WRITE_RELIABILITY=1 .venv/bin/python "
        "-m pytest tests/test_hostile_inputs.py`); a test fails when this page is stale or when "
        "any case does not exit with code 2 and one line. Each input runs `neolane` in a "
        "fresh folder holding the files named under *given*; every case must also leave each "
        "of those files byte-identical and create nothing, and be refused within seconds: the "
        f"cases with `{' '.join(SLOW)}` would simulate for half an hour, so their checks run "
        "before any simulation. Defect numbers are those of issue 13 ('-': a sibling; 25: the "
        "reception and incident settings of issue 25).",
        "",
        "The rule: **a refused command changes nothing the user has, every bad input gets exit "
        "code 2 and one line naming the problem, and memory stays bounded for any legal "
        "input.**",
        "",
        "## Limits",
        "",
        f"- `--seeds`: at most {MAX_SEEDS:,} per `neolane run`; the runs are simulated and "
        "summarised in batches (64 runs per thread), keeping 8 bytes per metric and run "
        "(about 260 bytes per seed: under 0.5 GB resident for 1,000,000 seeds).",
        f"- seeds: in [0, 2^62) (the noise streams key on a signed 64-bit seed); `--seed` at "
        f"most {MAX_SEED - MAX_SEEDS:,}; TOML integers must fit in 64 bits.",
        f"- a sweep or reproduction: at most {MAX_SWEEP_RUNS:,} runs (points x seeds), checked "
        "before the grid is expanded; `name` is a plain file name.",
        f"- `--trajectories` / `--plot`: the engine pre-allocates a row per vehicle that fits "
        f"on the road at each record; runs needing more than {MAX_RECORDING_BYTES / 2 ** 30:g} "
        "GiB are refused before simulating, with the size they would need.",
        "- result stores: only neolane stores are opened (by the file's header, then its `runs` "
        "table); a store written before a setting existed that, at its default, reproduces the "
        "runs before it (`runs.grid.UNKEYED_AT_DEFAULT`: `idm.v0_spread`) is not "
        "refused: a sweep adds the column (one transaction: an interruption leaves the store "
        "as it was), a reader sees it through a temporary view and changes nothing "
        "(`tests/test_hostile_store.py`); reading is read-only, DuckDB's extension "
        "auto-install and auto-load are off; a "
        "sweep releases the file between batch commits, so `neolane results export` reads a "
        "store while a sweep writes it.",
        "",
        f"## Cases: {ok} of {len(outcomes)} refused with exit code 2, one line, nothing changed",
        "",
        "| defect | given | input | exit code | message |",
        "|---|---|---|---|---|",
    ]
    for case, out in zip(CASES, outcomes):
        argv = " ".join(shlex.quote(a) for a in case.argv)
        if len(argv) > 120:
            argv = argv[:117] + "..."
        msg = " / ".join(_message(line) for line in out.lines) or "(nothing)"
        given = _cell(case.given) or "-"
        lines.append(f"| {case.defect} | {given} | `neolane {argv}` | {out.code} | {msg} |")
    return "\n".join(lines) + "\n"


def test_reliability_page_is_generated_and_up_to_date(outcomes):
    page = reliability_page(outcomes)
    if os.environ.get("NEOLANE_WRITE_RELIABILITY"):
        DOC.write_text(page, encoding="utf-8")
    assert DOC.read_text(encoding="utf-8") == page, (
        "docs/reliability.md is stale: NEOLANE_WRITE_RELIABILITY=1 .venv/bin/python -m pytest "
        "tests/test_hostile_inputs.py")
