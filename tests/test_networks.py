"""Tests of the 23-section test highway (nlk.networks.build); real netconvert and libsumo."""


import numpy as np
import pytest

from nlk.networks import build
from nlk.networks import (
    SECTIONS,
    build_test_highway,
    lane_centerline,
    read_sections_csv,
    section_at,
    sections,
    test_highway_files,
)


def test_section_table():
    assert len(SECTIONS) == 23
    assert [s.index for s in SECTIONS] == list(range(23))
    straights = [s for s in SECTIONS if s.kind == "straight"]
    curves = [s for s in SECTIONS if s.kind == "curve"]
    assert len(straights) == 13 and all(s.length_m == 400.0 for s in straights)
    assert all(s.radius_m is None and s.direction == "none" for s in straights)
    assert len(curves) == 10
    assert sorted(s.radius_m for s in curves) == [620.0 + 30 * k for k in range(10)]
    dirs = [s.direction for s in curves]
    assert dirs.count("left") == 5 and dirs.count("right") == 5
    assert all(a != b for a, b in zip(dirs, dirs[1:]))
    assert SECTIONS[0].kind == "straight" and SECTIONS[-1].kind == "straight"
    # no two curves adjacent
    assert all(not (a.kind == b.kind == "curve") for a, b in zip(SECTIONS, SECTIONS[1:]))
    total = sum(s.length_m for s in SECTIONS)
    assert abs(total - 14000.0) <= 140.0
    for a, b in zip(SECTIONS, SECTIONS[1:]):
        assert b.start_m == pytest.approx(a.end_m)
    assert section_at(0.0).index == 0
    assert section_at(810.0).index == 2
    assert section_at(1e9).index == 22
    with pytest.raises(Exception):
        SECTIONS[0].length_m = 1.0  # frozen


def test_shipped_csv_matches_table():
    assert read_sections_csv() == list(SECTIONS)
    header = test_highway_files()["sections"].read_text().splitlines()[0]
    assert header == "index,kind,direction,radius_m,start_m,length_m"


def test_rebuild_byte_identical(tmp_path):
    built = build_test_highway(tmp_path)
    shipped = test_highway_files()
    assert set(built) == set(shipped)
    for key, path in shipped.items():
        assert path.is_file(), path
        assert built[key].read_bytes() == path.read_bytes(), key
    assert b"generated on" not in built["net"].read_bytes()


def test_netconvert_failure_raises_nlkerror(tmp_path, monkeypatch):
    from nlk.plugin.errors import NLKError

    monkeypatch.setattr(build, "NETCONVERT_OPTIONS", ("--node-files", "missing.nod.xml"))
    with pytest.raises(NLKError, match="netconvert failed"):
        build_test_highway(tmp_path)


def test_net_loads_lanes_and_speeds():
    import sumolib

    net = sumolib.net.readNet(str(test_highway_files()["net"]), withInternal=True)
    for sec in SECTIONS:
        edge = net.getEdge(sec.edge_id)
        assert edge.getLaneNumber() == 2
        assert edge.getLength() == pytest.approx(sec.length_m, abs=0.5)
    for edge in net.getEdges(withInternal=True):
        for lane in edge.getLanes():
            assert lane.getWidth() == pytest.approx(4.0)
            assert lane.getSpeed() == pytest.approx(33.528)
    # no turnarounds: each normal lane connects only straight on, to the same lane index
    for sec in SECTIONS[:-1]:
        for lane in net.getEdge(sec.edge_id).getLanes():
            outs = lane.getOutgoing()
            assert [c.getTo().getID() for c in outs] == [f"s{sec.index + 1:02d}"]


def _curvature_profile(poly):
    d = np.diff(poly, axis=0)
    seg = np.hypot(d[:, 0], d[:, 1])
    head = np.arctan2(d[:, 1], d[:, 0])
    dh = (np.diff(head) + np.pi) % (2 * np.pi) - np.pi
    kappa = dh / (0.5 * (seg[:-1] + seg[1:]))
    s_vertex = np.cumsum(seg)[:-1]  # arc length of interior vertices
    return seg, dh, kappa, s_vertex


@pytest.mark.parametrize("lane", [0, 1])
def test_lane_centerline_geometry(lane):
    poly = lane_centerline(lane)
    assert poly.ndim == 2 and poly.shape[1] == 2 and poly.dtype == float
    seg, dh, kappa, s_v = _curvature_profile(poly)
    assert seg.min() > 0  # duplicates removed
    assert np.degrees(np.abs(dh)).max() < 0.5  # heading continuous, junctions included
    assert abs(seg.sum() - 14000.0) <= 140.0
    recs = sections(lane_index=lane)
    assert recs[0].start_m == 0.0 and recs[-1].end_m == pytest.approx(seg.sum())
    worst = 0.0
    for rec in recs:
        inside = (s_v > rec.start_m + 5.0) & (s_v < rec.end_m - 5.0)
        if rec.kind == "straight":
            assert np.all(np.abs(kappa[inside]) < 1e-6)
            continue
        outer = (lane == 0) == (rec.direction == "left")  # lane 0 is the right lane
        r_lane = rec.radius_m + (2.0 if outer else -2.0)
        sign = 1.0 if rec.direction == "left" else -1.0
        assert inside.sum() > 400
        err = np.abs(sign * kappa[inside] * r_lane - 1.0)
        worst = max(worst, float(err.max()))
        # lane arc length of the curve is the design length scaled by (R +- 2) / R
        assert rec.length_m == pytest.approx(880.0 * r_lane / rec.radius_m, abs=0.5)
    assert worst < 0.01


def test_lane_offsets_from_design_line():
    nodes = build.design_nodes()
    p0, p1 = lane_centerline(0), lane_centerline(1)
    for p in nodes[1:-1]:
        assert np.min(np.hypot(*(p0 - p).T)) == pytest.approx(2.0, abs=0.01)
        assert np.min(np.hypot(*(p1 - p).T)) == pytest.approx(2.0, abs=0.01)
    # right lane is on the right: first straight heads east, so lane 0 has y = -2
    assert p0[0, 1] == pytest.approx(-2.0) and p1[0, 1] == pytest.approx(2.0)


def test_sumocfg_runs_with_libsumo():
    import libsumo

    cfg = str(test_highway_files()["config"])
    libsumo.start(["sumo", "-c", cfg, "--no-step-log", "true", "--no-warnings", "true"])
    try:
        assert libsumo.simulation.getDeltaT() == pytest.approx(0.1)
        libsumo.vehicle.add("ego", "highway", typeID="ego75", departSpeed="max")
        speeds = []
        for _ in range(300):
            libsumo.simulationStep()
            speeds.append(libsumo.vehicle.getSpeed("ego"))
        assert libsumo.vehicle.getRoadID("ego").startswith(("s", ":"))
        dist = libsumo.vehicle.getDistance("ego")
        assert dist == pytest.approx(30.0 * 33.528, rel=0.05)
        assert max(speeds) == pytest.approx(33.528, abs=1e-6)
    finally:
        libsumo.close()
