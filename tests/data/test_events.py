"""Labelled, force-plate and kinematic gait events on the 24 shared walking trials."""

from __future__ import annotations

import numpy as np
import pytest

from gait_mjx.data.events import (EventConfig, agreement, dead_band_n, detect_events, event_kinematics,
                                  force_plate_events, kinematic_events, labelled_events, match_events)


@pytest.fixture(scope="session")
def all_events(trial_results, marker_map):
    out = []
    for t in trial_results:
        lab = labelled_events(t.ms)
        fp = force_plate_events(t.ms, t.kin)
        kin = kinematic_events(event_kinematics(t.ms, marker_map))
        out.append((t, lab, fp, kin))
    return out


def _pool(all_events, a_idx, b_idx):
    d = {"strike": [], "off": []}
    for row in all_events:
        for ea, _, x in match_events(row[a_idx], row[b_idx], 100.0):
            d[ea.kind].append(x)
    return {k: np.array(v) for k, v in d.items()}


def _show(name, d):
    for k, v in d.items():
        print(f"{name:>22} {k:>6}: n={v.size:3d} mean={v.mean():+5.2f} sd={v.std():4.2f} max|d|={np.abs(v).max():4.1f} "
              f"within 2 frames={np.mean(np.abs(v) <= 2):.0%}")


def test_force_plate_events_only_for_feet_on_plates(all_events):
    for t, lab, fp, _ in all_events:
        assert len(t.ms.force_plates) == 2
        # each plate sees one full contact: one strike and one off, of the foot the labels put there
        assert sorted(e.kind for e in fp) == ["off", "off", "strike", "strike"], t.path
        for e in fp:
            assert any(l.kind == e.kind and l.side == e.side and abs(l.time_s - e.time_s) < 0.1 for l in lab), (t.path, e)
        assert 45.0 <= dead_band_n(t.ms.force_plates[0].fz) <= 55.0  # Fz zeroed below ~50 N in these files


def test_labelled_vs_force_plate(all_events):
    d = _pool(all_events, 2, 1)  # labelled - force plate, frames
    print()
    _show("labelled - force plate", d)
    s = d["strike"]
    assert s.size == 48
    assert np.mean(np.abs(s) <= 2.0) >= 0.95 and np.abs(s).max() <= 3.0
    # foot off: the 50 N dead band makes the plate lose the foot early; the labels are later on average
    o = d["off"]
    assert o.size == 48 and o.mean() > 1.0 and np.median(np.abs(o)) <= 2.5


def test_kinematic_vs_labelled_and_force_plate(all_events):
    kl = _pool(all_events, 1, 3)  # kinematic - labelled
    kf = _pool(all_events, 2, 3)  # kinematic - force plate
    print()
    _show("kinematic - labelled", kl)
    _show("kinematic - force plate", kf)
    for kind in ("strike", "off"):
        v = kl[kind]
        assert v.size >= 60
        assert abs(v.mean()) < 0.5 and v.std() < 1.3
        assert np.mean(np.abs(v) <= 2.0) >= 0.88 and np.abs(v).max() <= 4.0
    s = kf["strike"]
    assert s.size >= 30 and np.mean(np.abs(s) <= 2.0) >= 0.85 and np.abs(s).max() <= 3.5


def test_no_spurious_kinematic_events(all_events):
    for t, lab, _, kin in all_events:
        for e in kin:
            assert any(l.kind == e.kind and l.side == e.side and abs(l.time_s - e.time_s) < 0.06 for l in lab), (t.path, e)


def test_agreement_summary_and_auto_source(all_events, marker_map):
    t, lab, fp, kin = all_events[0]
    a = agreement(fp, lab, 100.0)
    assert set(a) == {"strike", "off"} and a["strike"]["n"] == 2
    assert detect_events(t.ms, t.kin) == lab  # auto: the file's labels win
    t.ms.events, saved = [], t.ms.events
    try:
        auto = detect_events(t.ms, t.kin, EventConfig(), event_kinematics(t.ms, marker_map))
    finally:
        t.ms.events = saved
    assert {e.source for e in auto} == {"force_plate", "kinematic"}
    assert len([e for e in auto if e.kind == "strike"]) >= 3
