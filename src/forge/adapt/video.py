"""Rollout videos with MuJoCo's offscreen renderer."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from forge.errors import ForgeError
from forge.tasks import Policy, TaskSpec, run_episode


def record_video(
    task: TaskSpec, policy: Policy, path: str | Path, seed: int = 0, fps: int | None = None, max_steps: int | None = None
) -> Path:
    """Render one deterministic episode to an .mp4 (or .gif) file.

    Offscreen rendering needs an OpenGL backend; FORGE asks MuJoCo for EGL unless ``MUJOCO_GL`` is set.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    path = Path(path)
    try:
        limit = {} if max_steps is None else {"max_episode_steps": int(max_steps)}
        env = task.make_env(render_mode="rgb_array", **limit)
        follow_with_tracking_camera(env)
        episode = run_episode(task, env, policy, seed=seed, record_frames=True)
        env_fps = int(env.metadata.get("render_fps", 30))
        env.close()
    except Exception as exc:  # no GL platform: one clear sentence, not a driver traceback
        raise ForgeError(
            f"offscreen rendering is not available here ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); "
            "install EGL (libegl1) or OSMesa and set MUJOCO_GL=egl or MUJOCO_GL=osmesa"
        ) from None
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    frames = [np.asarray(f) for f in episode.frames if f is not None]
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    imageio.mimsave(tmp, frames, fps=fps or env_fps)
    os.replace(tmp, path)
    return path


def follow_with_tracking_camera(env, name: str = "track") -> bool:
    """Render through the model's tracking camera when it has one (Gymnasium's cheetah and humanoids
    define ``track``, which follows the body's centre of mass); the default free camera stays put and
    a runner leaves the frame within seconds. Returns whether the camera was switched."""
    renderer = getattr(env.unwrapped, "mujoco_renderer", None)
    model = getattr(env.unwrapped, "model", None)
    if renderer is None or model is None or not hasattr(renderer, "camera_id"):
        return False
    import mujoco

    camera = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if camera < 0:
        return False
    renderer.camera_id = camera
    return True
