"""Shared fixtures of the data tests: the real trials of ../shared/gait-data, parsed once per session."""

from __future__ import annotations

import pathlib

import pytest

SHARED = pathlib.Path(__file__).resolve().parents[2].parent / "shared" / "gait-data"
SOURCE = SHARED / "schreiber-moissenet-2019"
SUBJECTS = ("2014001", "2014004", "2014007", "2014015", "2014019", "2014022",
            "2014031", "2014048", "2014050", "2015007", "2015032", "2015043")


def _need_data():
    if not (SOURCE / "anthropometrics.csv").is_file():
        pytest.skip(f"shared gait data not found at {SOURCE} (clone the repo beside ../shared/gait-data)")


@pytest.fixture(scope="session")
def source() -> pathlib.Path:
    _need_data()
    return SOURCE


@pytest.fixture(scope="session")
def marker_map():
    from gait_mjx.data.marker_map import load_marker_map

    return load_marker_map()


@pytest.fixture(scope="session")
def subjects_data(source, marker_map):
    """SubjectData (trials read, filtered, cut into cycles) of all 12 subjects."""
    from gait_mjx.data import build

    anthro = build.read_anthropometrics(source)
    return {sid: build.load_subject(source / sid, sid, anthro[sid], marker_map) for sid in SUBJECTS}


@pytest.fixture(scope="session")
def references(subjects_data):
    """SubjectReference of all 12 subjects (one harmonic count), keyed by id."""
    from gait_mjx.data import build

    refs = build.fit_all(list(subjects_data.values()))
    return {r.subject_id: r for r in refs}


@pytest.fixture(scope="session")
def trial_results(subjects_data):
    return [t for sd in subjects_data.values() for t in sd.trials]


@pytest.fixture(scope="session")
def real_trial(source):
    from gait_mjx.data.io import read_trial

    return read_trial(source / "2014001" / "2014001_C4_05.c3d")
