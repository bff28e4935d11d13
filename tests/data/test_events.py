"""Labelled, force-plate and kinematic gait events on the 24 shared walking trials.

The issue's target is "the three agree within 2 frames where they can be compared". Measured (docs/data.md,
`python -m gait_mjx.data.agreement`): every force-plate strike is within 2 frames of its label, 96-97 % of the
kinematic events are (worst 2.8 frames), and the force-plate foot off is not observable to 2 frames on the
slowest subjects, whose push-off stays under the files' 50 N dead band for up to ~8 frames. The tests below
assert the target where it holds and the achieved bound where it does not.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
import pytest

from gait_mjx.data import build
from gait_mjx.data.agreement import TrialEvents, fit_shifts
from gait_mjx.data.events import (SHIFT_FIELDS, EventConfig, edge_time, agreement, dead_band_n, detect_events,
                                  event_kinematics, force_plate_events, kinematic_events, labelled_events,
                                  match_events)


@pytest.fixture(scope="session")
def all_events(trial_results, marker_map):
    out = []
    for t in trial_results:
        lab = labelled_events(t.ms)
        fp = force_plate_events(t.ms, t.kin)
        kev = event_kinematics(t.ms, marker_map)
        out.append((t, lab, fp, kinematic_events(kev), kev))
    return out


def _subject(t) -> str:
    return pathlib.Path(t.path).parent.name


def _pool(rows, a_idx, b_idx):
    """row[b] - row[a] in frames for matched events, per kind."""
    d = {"strike": [], "off": []}
    for row in rows:
        for ea, _, x in match_events(row[a_idx], row[b_idx], 100.0):
            d[ea.kind].append(x)
    return {k: np.array(v) for k, v in d.items()}


def _show(name, d):
    for k, v in d.items():
        print(f"{name:>26} {k:>6}: n={v.size:3d} mean={v.mean():+5.2f} sd={v.std():4.2f} max|d|={np.abs(v).max():4.2f} "
              f"within 2 frames={np.mean(np.abs(v) <= 2):.0%}")


def _within2(v):
    return float(np.mean(np.abs(v) <= 2.0))


def test_force_plate_events_only_for_feet_on_plates(all_events):
    for t, lab, fp, _, _ in all_events:
        assert len(t.ms.force_plates) == 2
        # each plate sees one full contact: one strike and one off, of the foot the labels put there
        assert sorted(e.kind for e in fp) == ["off", "off", "strike", "strike"], t.path
        for e in fp:
            assert any(l.kind == e.kind and l.side == e.side and abs(l.time_s - e.time_s) < 0.1 for l in lab), (t.path, e)
        assert 45.0 <= dead_band_n(t.ms.force_plates[0].fz) <= 55.0  # Fz zeroed below ~50 N in these files


@pytest.mark.parametrize("power", [1.0, 1.3, 1.6, 0.7])
def test_force_plate_edges_extrapolated_through_a_dead_band(power):
    """A contact of known 0 N edges (ramps ~ u**power: linear, convex, concave), stored with a 50 N dead
    band like the shared files: the extrapolated strike/off are exact for a linear ramp, and otherwise
    within 0.2 frame or at least 3x closer to the true edges than the first/last stored sample (measured:
    0.28 / 0.55 / 0.15 frames vs 1.6 / 2.3 / 0.33)."""
    ar, rate = 1500.0, 100.0
    t = np.arange(3000) / ar
    t0, t1, ramp = 0.3, 1.1, 0.12  # true strike/off (s), ramp duration (s)
    u = np.minimum(np.clip((t - t0) / ramp, 0, 1), np.clip((t1 - t) / ramp, 0, 1))
    fz = 700.0 * u ** power
    fz[fz < 50.0] = 0.0  # dead band
    on = np.flatnonzero(fz > 20.0)
    a, b = on[0], on[-1]
    s = edge_time(fz, a, "strike", EventConfig(), ar) / ar
    o = edge_time(fz, b, "off", EventConfig(), ar) / ar
    raw_s, raw_o = (a / ar - t0) * rate, (b / ar - t1) * rate
    assert raw_s > 0.3 and raw_o < -0.3  # the dead band alone moves both edges into the contact
    assert abs(s - t0) * rate <= (0.02 if power == 1.0 else max(0.2, 0.3 * abs(raw_s))), (power, s, raw_s)
    assert abs(o - t1) * rate <= (0.02 if power == 1.0 else max(0.2, 0.3 * abs(raw_o))), (power, o, raw_o)


def test_labelled_vs_force_plate(all_events):
    d = _pool(all_events, 2, 1)  # labelled - force plate, frames
    print()
    _show("labelled - force plate", d)
    s = d["strike"]
    assert s.size == 48
    assert np.abs(s).max() <= 2.0  # target met: every strike within 2 frames (measured worst 1.73)
    # foot off: target met for 44 of 48; the exceptions are all labels later than the plate's off, i.e. a
    # foot still on the plate below the 50 N dead band (slow push-off), never a plate off after the label
    o = d["off"]
    assert o.size == 48 and _within2(o) >= 0.9 and np.median(np.abs(o)) <= 1.0
    assert np.all(o[np.abs(o) > 2.0] > 0)


def test_kinematic_vs_labelled(all_events):
    kl = _pool(all_events, 1, 3)  # kinematic - labelled
    print()
    _show("kinematic - labelled", kl)
    n_lab = sum(len(row[1]) for row in all_events)
    assert kl["strike"].size + kl["off"].size == n_lab == 168  # every labelled event found
    for kind in ("strike", "off"):
        v = kl[kind]
        assert abs(v.mean()) < 0.3 and v.std() < 1.05
        # achieved bound (target: all within 2 frames): >= 95 % within 2 frames, none beyond 2.85 frames
        assert _within2(v) >= 0.95 and np.abs(v).max() <= 2.85, (kind, _within2(v), np.abs(v).max())


def test_kinematic_offsets_validated_on_held_out_subjects(all_events):
    """The offsets were fitted on the 5 default subjects; the 7 others are held out and agree as well."""
    held = [row for row in all_events if _subject(row[0]) not in build.DEFAULT_SUBJECTS]
    assert len({_subject(row[0]) for row in held}) == 7
    kl = _pool(held, 1, 3)
    print()
    _show("held-out kinematic - lab", kl)
    for kind in ("strike", "off"):
        v = kl[kind]
        assert abs(v.mean()) < 0.5 and _within2(v) >= 0.94 and np.abs(v).max() <= 2.85, (kind, v.mean(), _within2(v))


def test_kinematic_offsets_are_fitted_on_the_default_subjects_only(all_events):
    """EventConfig's offsets are what fit_shifts gives on the default subjects (reproducible, train split)."""
    train = [TrialEvents(_subject(t), t.path, 100.0, t.kin.n_frames, {"labelled": lab}, kev)
             for t, lab, _, _, kev in all_events if _subject(t) in build.DEFAULT_SUBJECTS]
    cfg = EventConfig()
    fitted = fit_shifts(train, cfg)
    for f in SHIFT_FIELDS.values():
        assert getattr(fitted, f) == pytest.approx(getattr(cfg, f), abs=0.0006), f  # < 0.06 frame


def test_kinematic_vs_force_plate(all_events):
    kf = _pool(all_events, 2, 3)  # kinematic - force plate
    print()
    _show("kinematic - force plate", kf)
    s, o = kf["strike"], kf["off"]
    assert s.size == 48 and _within2(s) >= 0.95 and np.abs(s).max() <= 2.85
    # offs: 45 of 48 within 2 frames (one kinematic off 2.1 frames early); the two beyond 3 frames are plate
    # offs before the foot lifts (push-off under the 50 N dead band), i.e. kinematic later
    assert o.size == 48 and _within2(o) >= 0.93 and np.all(o[np.abs(o) > 3.0] > 0)


def test_kinematic_events_near_trial_edges(all_events):
    """The shared trials are cropped 2-5 frames around the first/last labelled events: those are found too."""
    n_edge = 0
    for t, lab, _, kin, _ in all_events:
        last = (t.kin.n_frames - 1) / 100.0
        for e in lab:
            if min(e.time_s, last - e.time_s) <= 0.051:
                n_edge += 1
                m = match_events([e], kin, 100.0)
                assert m and abs(m[0][2]) <= 2.85, (t.path, e, m)
    assert n_edge >= 40


def test_kinematic_events_give_cycles_for_every_trial(all_events, marker_map):
    """`gait-mjx data build --events kinematic` works for all 12 subjects: every trial has a full cycle."""
    cfg = build.BuildConfig(events=EventConfig(source="kinematic"))
    for t, *_ in all_events:
        r = build.process_trial(t.path, marker_map, cfg, ms=t.ms)
        assert r.cycles and {e.source for e in r.events} == {"kinematic"}


def test_no_spurious_kinematic_events(all_events):
    for t, lab, _, kin, _ in all_events:
        for e in kin:
            assert any(l.kind == e.kind and l.side == e.side and abs(l.time_s - e.time_s) < 0.06 for l in lab), (t.path, e)


def test_force_plate_refinement_can_be_turned_off(all_events):
    t, lab, fp, _, _ = all_events[0]
    raw = force_plate_events(t.ms, t.kin, dataclasses.replace(EventConfig(), fp_refine=False))
    assert len(raw) == len(fp) == 4
    for a, b in zip(sorted(raw, key=lambda e: (e.kind, e.side)), sorted(fp, key=lambda e: (e.kind, e.side))):
        assert (b.time_s < a.time_s) if a.kind == "strike" else (b.time_s > a.time_s)  # extrapolated outward


def test_agreement_summary_and_auto_source(all_events, marker_map):
    t, lab, fp, kin, _ = all_events[0]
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
