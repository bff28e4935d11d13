"""Video of a recorded walker: MuJoCo's offscreen renderer replaying recorded ``qpos`` on the C model.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is first imported, so the rendering
runs in a child process (``python -m gait_mjx.evaluation.video``), once per backend until one works:
the user's ``MUJOCO_GL`` if set, else ``egl`` (GPU or Mesa's EGL), then ``osmesa`` (software). A GL
failure or crash in the child cannot take the evaluation down; without any working backend
:func:`render_video` returns ``None`` and a message saying what to install (never an exception).

What to install (Debian/Ubuntu):
* EGL:    ``apt-get install libegl1 libgl1-mesa-dri`` (with an NVIDIA GPU its driver's libEGL_nvidia works)
* OSMesa: ``apt-get install libosmesa6``
MP4 needs ``imageio-ffmpeg`` (a dependency of gait_mjx); without ffmpeg a GIF is written instead.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pathlib
import subprocess
import sys
import tempfile

import numpy as np

DEFAULT_BACKENDS = ("egl", "osmesa")
INSTALL_HINT = (
    "install an offscreen OpenGL library and retry: 'apt-get install libegl1 libgl1-mesa-dri' (EGL) or "
    "'apt-get install libosmesa6' (OSMesa), or set MUJOCO_GL to a backend that works here"
)


@dataclasses.dataclass
class VideoResult:
    path: pathlib.Path | None
    backend: str | None
    message: str
    tried: list[tuple[str, str]]  # (backend, outcome)


def backends() -> list[str]:
    user = os.environ.get("MUJOCO_GL", "").strip().lower()
    if user in ("disable", "disabled", "off", "false", "0"):
        return []
    out = [user] if user else []
    return out + [b for b in DEFAULT_BACKENDS if b not in out]


def render_video(
    model,
    qpos: np.ndarray,
    dt: float,
    out_path: pathlib.Path,
    fps: int = 30,
    width: int = 640,
    height: int = 400,
    camera: str = "side",
    timeout_s: float = 300.0,
    title: str = "",
) -> VideoResult:
    """Replay ``qpos`` [T, nq] (recorded every ``dt`` s) on ``model`` (a ``mujoco.MjModel``) into ``out_path``.

    ``out_path`` ending in .mp4 is written with ffmpeg, or as .gif when ffmpeg is missing. Returns a
    VideoResult; ``path`` is None when no GL backend worked (``message`` says why and what to install).
    """
    import mujoco

    out_path = pathlib.Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    qpos = np.asarray(qpos, dtype=np.float64)
    ok_rows = np.all(np.isfinite(qpos), axis=1)
    if not ok_rows.all():  # replay only up to the first non-finite state
        qpos = qpos[: int(np.argmin(ok_rows))]
    if qpos.shape[0] == 0:
        return VideoResult(None, None, "video skipped: no finite states to replay", [])
    stride = max(1, int(round(1.0 / (fps * dt))))
    frames_qpos = qpos[::stride]
    fps_eff = 1.0 / (stride * dt)
    tried: list[tuple[str, str]] = []
    cand = backends()
    if not cand:
        return VideoResult(None, None, "video skipped: MUJOCO_GL disables rendering", tried)
    with tempfile.TemporaryDirectory(prefix="gait_mjx_video_") as tmp:
        mjb = pathlib.Path(tmp) / "model.mjb"
        mujoco.mj_saveModel(model, str(mjb), None)
        npz = pathlib.Path(tmp) / "qpos.npz"
        np.savez(npz, qpos=frames_qpos)
        for b in cand:
            env = dict(os.environ, MUJOCO_GL=b)
            if b in ("egl", "osmesa"):
                env["PYOPENGL_PLATFORM"] = b
            else:
                env.pop("PYOPENGL_PLATFORM", None)
            env.setdefault("JAX_PLATFORMS", "cpu")
            cmd = [sys.executable, "-m", "gait_mjx.evaluation.video", "--mjb", str(mjb), "--npz", str(npz),
                   "--out", str(out_path), "--fps", f"{fps_eff:.6f}", "--width", str(width), "--height", str(height),
                   "--camera", camera]
            try:
                p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout_s)
            except subprocess.TimeoutExpired:
                tried.append((b, f"timed out after {timeout_s:.0f} s"))
                continue
            last = [line for line in p.stdout.splitlines() if line.startswith("{")]
            if p.returncode == 0 and last:
                info = json.loads(last[-1])
                path = pathlib.Path(info["path"])
                tried.append((b, "ok"))
                return VideoResult(path, b, f"video written with MUJOCO_GL={b}: {path.name} ({info['frames']} frames)", tried)
            err = (p.stderr.strip().splitlines() or ["exit code %d" % p.returncode])[-1]
            tried.append((b, err[:300]))
    why = "; ".join(f"{b}: {e}" for b, e in tried)
    return VideoResult(None, None, f"video skipped: no OpenGL backend worked ({why}); {INSTALL_HINT}", tried)


def _floor_marks(mujoco, scene, x_centre: float, spacing: float = 0.5, half_range: float = 4.0) -> None:
    """Stripes on the floor every ``spacing`` m so forward motion is visible under the tracking camera."""
    x0 = np.floor((x_centre - half_range) / spacing) * spacing
    for k in range(int(2 * half_range / spacing) + 1):
        if scene.ngeom >= scene.maxgeom:
            return
        x = x0 + k * spacing
        major = abs(x / 1.0 - round(x / 1.0)) < 1e-6
        g = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(
            g, mujoco.mjtGeom.mjGEOM_BOX, np.array([0.01 if major else 0.005, 0.6, 0.0005]),
            np.array([x, 0.0, 0.0005]), np.eye(3).ravel(),
            np.array([0.15, 0.15, 0.15, 1.0] if major else [0.4, 0.4, 0.4, 1.0], dtype=np.float32),
        )
        scene.ngeom += 1


def _child(argv: list[str] | None = None) -> int:
    """Child process: render frames with the backend MUJOCO_GL names and write the file."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--mjb", required=True)
    ap.add_argument("--npz", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=400)
    ap.add_argument("--camera", default="side")
    a = ap.parse_args(argv)
    import mujoco

    model = mujoco.MjModel.from_binary_path(a.mjb)
    # the offscreen buffer must hold the frame
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, a.width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, a.height)
    # light that follows the camera (the model's own light stays at the start as the walker moves on)
    model.vis.headlight.ambient[:] = [0.35, 0.35, 0.35]
    model.vis.headlight.diffuse[:] = [0.6, 0.6, 0.6]
    data = mujoco.MjData(model)
    qpos = np.load(a.npz)["qpos"]
    cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, a.camera)
    renderer = mujoco.Renderer(model, a.height, a.width)
    frames = []
    try:
        for q in qpos:
            data.qpos[:] = q
            data.qvel[:] = 0
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam_id if cam_id >= 0 else -1)
            _floor_marks(mujoco, renderer.scene, float(q[0]))
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    out = pathlib.Path(a.out)
    import imageio.v2 as imageio

    written = None
    if out.suffix.lower() == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401

            with imageio.get_writer(out, fps=a.fps, codec="libx264", quality=7, macro_block_size=8) as w:
                for f in frames:
                    w.append_data(f)
            written = out
        except Exception as e:  # no ffmpeg: fall back to GIF
            print(f"mp4 failed ({e}); writing a GIF", file=sys.stderr)
            out = out.with_suffix(".gif")
    if written is None:
        imageio.mimsave(out, frames[::2], duration=2.0 / a.fps, loop=0)
        written = out
    print(json.dumps({"path": str(written), "frames": len(frames)}))
    sys.stdout.flush()
    os._exit(0)  # skip GL teardown at interpreter exit (OSMesa's atexit free can fail harmlessly)


if __name__ == "__main__":
    sys.exit(_child())
