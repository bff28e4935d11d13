"""Without a working GL backend the video is skipped with a message, never an exception."""

import numpy as np

from gait_mjx.envs.anthropometry import body_segments
from gait_mjx.envs.walker_model import build_model
from gait_mjx.evaluation import video


def _model_and_qpos():
    m = build_model(body_segments(1.7, 68.0))
    q = np.zeros((10, m.nq))
    q[:, 1] = 0.9
    return m, q


def test_disabled_gl_skips_with_a_message(monkeypatch, tmp_path):
    monkeypatch.setenv("MUJOCO_GL", "off")
    m, q = _model_and_qpos()
    r = video.render_video(m, q, 0.01, tmp_path / "v.mp4")
    assert r.path is None and "skipped" in r.message and not (tmp_path / "v.mp4").exists()


def test_no_working_backend_names_what_to_install(monkeypatch, tmp_path):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(video, "DEFAULT_BACKENDS", ("no-such-backend",))
    m, q = _model_and_qpos()
    r = video.render_video(m, q, 0.01, tmp_path / "v.mp4", timeout_s=120)
    assert r.path is None and r.tried and r.tried[0][0] == "no-such-backend"
    assert "libosmesa6" in r.message and "libegl1" in r.message


def test_non_finite_states_are_not_replayed(monkeypatch, tmp_path):
    monkeypatch.setenv("MUJOCO_GL", "off")
    m, q = _model_and_qpos()
    q[:] = np.nan
    r = video.render_video(m, q, 0.01, tmp_path / "v.mp4")
    assert r.path is None and "no finite states" in r.message
