"""Pictures of the arm from MuJoCo's offscreen renderer: the README picture and the look test.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is first imported, so rendering needs
a process that sets it before any import of mujoco (or of hydroarc_mj): ``hydroarc render`` runs in one
with ``MUJOCO_GL=egl`` (headless, through the system's EGL, e.g. Mesa) unless it is already set.

Each pose is rendered twice: the whole scene (layer ``scene``) and the cylinders alone (``cylinders``:
the tendons, with every geom and site group hidden), so that a test can find the cylinders' pixels.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from hydroarc_mj.arm.model import ModelIds, build_model, payload_geoms
from hydroarc_mj.run.motion import Q_GOAL, Q_START

CAMERA = "arm"          # scene.xml: frames the arm at rest and at the goal pose
POSES = {"rest": Q_START, "goal": Q_GOAL}
LAYERS = ("scene", "cylinders")


class NoGLContext(RuntimeError):
    """No OpenGL context could be made for offscreen rendering (no EGL, OSMesa or display)."""


def _options(layer: str) -> mujoco.MjvOption:
    opt = mujoco.MjvOption()
    if layer == "cylinders":
        opt.geomgroup[:] = 0
        opt.sitegroup[:] = 0
    elif layer != "scene":
        raise ValueError(f"layer must be one of {LAYERS}; got {layer!r}")
    return opt


def _renderer(m: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    # the offscreen framebuffer (640x480 unless the MJCF says otherwise) must hold the image; with that
    # settled, what Renderer() can still raise comes from making the GL context
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
    m.vis.global_.offheight = max(m.vis.global_.offheight, height)
    try:
        return mujoco.Renderer(m, height, width)
    except Exception as exc:   # each GL backend raises its own types (ImportError, RuntimeError, ...)
        raise NoGLContext(f"cannot render offscreen with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}: "
                          f"{type(exc).__name__}: {exc}") from exc


def render_views(width: int, height: int, payload: float = 0.0, camera: str = CAMERA) -> dict:
    """{(pose, layer): (height, width, 3) uint8 image} for every pose in POSES and layer in LAYERS.

    The payload sphere is drawn only when there is a payload (as in the recordings).
    """
    m = build_model(payload=payload)
    if payload == 0.0:
        m.geom_rgba[payload_geoms(m), 3] = 0.0
    if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
        raise ValueError(f"the scene has no camera {camera!r}")
    ids = ModelIds(m)
    d = mujoco.MjData(m)
    images = {}
    with _renderer(m, width, height) as renderer:
        for pose, q in POSES.items():
            d.qpos[ids.qpos] = q
            mujoco.mj_forward(m, d)
            for layer in LAYERS:
                renderer.update_scene(d, camera=camera, scene_option=_options(layer))
                images[pose, layer] = renderer.render().copy()
    return images


def side_by_side(images: dict, layer: str = "scene") -> np.ndarray:
    """The poses' views of one layer next to each other, in POSES order."""
    return np.concatenate([images[pose, layer] for pose in POSES], axis=1)
