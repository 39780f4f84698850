"""`neolane run --detectors/--heatmap/--fd`, the speed field and the figures' data."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from neolane.cli import main
from neolane.detectors import idm_equilibrium
from neolane.plots import _segments
from neolane.settings import IDMParams
from neolane.spacetime import speed_field

FAST = ["--horizon", "60", "--seeds", "1"]


def read_csv(path) -> dict:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


def test_cli_detector_table_conserves_the_vehicles_of_the_trajectories(tmp_path, capsys):
    det, traj = tmp_path / "det.csv", tmp_path / "fcd.csv"
    heat, fd = tmp_path / "heat.png", tmp_path / "fd.png"
    assert main(["run", "discretionary", "--incident", "stopped", "--inflow", "1500",
                 *FAST, "--record-every", "0.25", "--trajectories", str(traj),
                 "--detectors", str(det), "--detector-positions", "300,900",
                 "--detector-lanes", "1,2", "--detector-interval", "20",
                 "--heatmap", str(heat), "--fd", str(fd)]) == 0
    out = capsys.readouterr().out
    assert f"wrote {heat}" in out and f"wrote {fd}" in out and heat.stat().st_size > 0
    t = read_csv(det)
    assert list(t)[:5] == ["time_start", "time_end", "pos", "lane", "count"]
    assert sorted(set(t["lane"].astype(int))) == [1, 2]
    assert sorted(set(t["time_start"].astype(float))) == [0.0, 20.0, 40.0]
    f = read_csv(traj)
    vid, time, pos, lane = (f["id"].astype(int), f["time"].astype(float),
                            f["pos"].astype(float), f["lane"].astype(int))
    order = np.lexsort((time, vid))
    vid, pos, lane = vid[order], pos[order], lane[order]
    same = vid[1:] == vid[:-1]
    for xd in (300.0, 900.0):
        for ln in (1, 2):
            # positions are written to 1 mm: no vehicle sits within 1 mm of a detector
            passed = same & (pos[:-1] < xd) & (pos[1:] >= xd) & (lane[1:] == ln)
            m = (t["pos"].astype(float) == xd) & (t["lane"].astype(int) == ln)
            assert t["count"][m].astype(int).sum() == passed.sum() > 0


@pytest.mark.parametrize("argv, field", [
    (["--detectors", "d.txt"], "detectors"),
    (["--detectors", "d.csv", "--detector-lanes", "3"], "detector_lanes"),
    (["--detectors", "d.csv", "--detector-positions", "100,2500"], "detector_positions"),
    (["--fd", "fd.csv"], "fd"),
    (["--heatmap", "h.png", "--detector-interval", "0"], "detector_interval"),
])
def test_bad_detector_input_is_one_line_naming_the_field(argv, field, tmp_path, capsys,
                                                        monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "discretionary", *FAST, *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0]


def test_speed_field_is_the_mean_sample_speed_per_cell():
    fcd = {"time": np.array([0.0, 1.0, 2.0, 0.0, 12.0]),
           "pos": np.array([10.0, 30.0, 60.0, 10.0, 10.0]),
           "speed": np.array([20.0, 10.0, 30.0, 6.0, 8.0]),
           "lane": np.array([0, 0, 0, 1, 1])}
    field, x_edges, t_edges = speed_field(fcd, 2, 100.0, 20.0, dx=50.0, dt=10.0)
    assert list(x_edges) == [0.0, 50.0, 100.0] and list(t_edges) == [0.0, 10.0, 20.0]
    assert field[0, 0, 0] == 15.0  # (20 + 10) / 2
    assert field[0, 1, 0] == 30.0
    assert field[1, 0, 0] == 6.0 and field[1, 0, 1] == 8.0
    assert np.isnan(field[0, 0, 1]) and np.isnan(field[1, 1, 0])


def test_cav_segments_break_between_vehicles_and_lane_stays():
    fcd = {"id": np.array([5, 5, 5, 7, 7]), "time": np.array([0.0, 1.0, 3.0, 0.0, 1.0]),
           "pos": np.array([0.0, 20.0, 60.0, 5.0, 25.0])}
    t, x = _segments(fcd, np.ones(5, bool), np.array([0.0, 1.0, 2.0, 3.0]))
    # vehicle 5 leaves the lane at 2 s and comes back at 3 s: three polylines
    assert np.array_equal(t, [0.0, 1.0, np.nan, 3.0, np.nan, 0.0, 1.0], equal_nan=True)
    assert np.array_equal(x, [0.0, 20.0, np.nan, 60.0, np.nan, 5.0, 25.0], equal_nan=True)


def test_idm_equilibrium_curve_by_hand():
    k, q = idm_equilibrium(IDMParams(), n=200)
    # v = 10 m/s (the 100th of 200 speeds in [0, 20)): s_e = (2 + 12) / sqrt(1 - 1/16)
    s_e = 14.0 / np.sqrt(15.0 / 16.0)
    assert k[100] == pytest.approx(1000.0 / (s_e + 5.0))
    assert q[100] == pytest.approx(k[100] * 36.0)
    assert k[0] == pytest.approx(1000.0 / 7.0) and q[0] == 0.0  # jam: gap s0
    assert k[-1] == 0.0 and q[-1] == 0.0
