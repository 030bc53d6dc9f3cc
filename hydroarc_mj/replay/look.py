"""Pictures of a machine from MuJoCo's offscreen renderer: the README picture and the look test.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is first imported, so rendering needs
a process that sets it before any import of mujoco (or of hydroarc_mj): ``hydroarc render`` runs in one
with ``MUJOCO_GL=egl`` (headless, through the system's EGL, e.g. Mesa) unless it is already set.

Each pose is rendered twice: the whole scene (layer ``scene``) and the cylinders alone (``cylinders``:
the tendons, with every geom and site group hidden), so that a test can find the cylinders' pixels.
The machine is the paper arm unless named (``machine``: a name or an MJCF, :func:`load_machine`); the
view is its camera (:data:`CAMERAS`: the first the model has), else MuJoCo's free camera, which looks at
the model's centre from 1.5 times its extent (``model.stat``), whatever the machine's size.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from hydroarc_mj.arm.machine import Machine, load_machine
from hydroarc_mj.arm.model import ModelIds, payload_geoms, set_pose
from hydroarc_mj.run.cases import PAPER_MACHINE, get_case, machine_cases
from hydroarc_mj.run.motion import Q_GOAL, Q_START

# the camera of the view, the first the model has: the excavator's "machine", the paper arm's "arm"
# (arm_scene.xml: frames the arm at rest and at the goal pose)
CAMERAS = ("machine", "arm")
FREE_CAMERA_DISTANCE = 1.5   # [extents] MuJoCo's free camera: this far from the model's centre
POSES = {"rest": Q_START, "goal": Q_GOAL}   # the paper arm's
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


def free_camera(m: mujoco.MjModel) -> mujoco.MjvCamera:
    """MuJoCo's free camera of a model: at the model's centre, FREE_CAMERA_DISTANCE extents away, from
    <visual><global azimuth, elevation> (what MuJoCo's viewer starts with)."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = m.stat.center
    cam.distance = FREE_CAMERA_DISTANCE * m.stat.extent
    cam.azimuth = m.vis.global_.azimuth
    cam.elevation = m.vis.global_.elevation
    return cam


def view_camera(m: mujoco.MjModel, camera: str | None = None) -> str | mujoco.MjvCamera:
    """The camera of the view: ``camera`` (a name the model must have), else the first of CAMERAS the model
    has, else :func:`free_camera`."""
    if camera is not None:
        if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            raise ValueError(f"the scene has no camera {camera!r}")
        return camera
    for name in CAMERAS:
        if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, name) >= 0:
            return name
    return free_camera(m)


def machine_poses(machine: Machine) -> dict:
    """The poses to render, by name: the paper arm's POSES; another machine's rest pose (its home key) and,
    for a shipped machine with cases, the goal pose of its first case's motion."""
    if machine.shipped and machine.name == PAPER_MACHINE:
        return dict(POSES)
    poses = {"rest": tuple(machine.home)}
    if machine.shipped:
        try:
            poses["goal"] = tuple(get_case(machine_cases(machine.name)[0], machine.name).reference_motion().q_goal)
        except (ValueError, IndexError):
            pass
    return poses


def render_views(width: int, height: int, payload: float = 0.0, camera: str | None = None,
                 machine: str | Machine | None = None, poses: dict | None = None) -> dict:
    """{(pose, layer): (height, width, 3) uint8 image} for every pose (default :func:`machine_poses`: the
    paper arm's POSES) and layer in LAYERS, of ``machine`` (default the paper arm) seen from ``camera``
    (default :func:`view_camera`).

    The payload sphere is drawn only when there is a payload (as in the recordings).
    """
    machine = load_machine(machine)
    poses = machine_poses(machine) if poses is None else dict(poses)
    m = machine.build(payload=payload)
    if payload == 0.0:
        m.geom_rgba[payload_geoms(m), 3] = 0.0
    cam = view_camera(m, camera)
    ids = ModelIds(m)
    d = mujoco.MjData(m)
    images = {}
    with _renderer(m, width, height) as renderer:
        for pose, q in poses.items():
            q = np.asarray(q, dtype=float)
            if q.shape != (ids.n,):
                raise ValueError(f"pose {pose!r}: {machine.name} has {ids.n} joints {list(ids.joint_names)}; "
                                 f"got {q.shape[0] if q.ndim == 1 else q.shape} angles")
            set_pose(m, d, ids, q)
            mujoco.mj_forward(m, d)
            for layer in LAYERS:
                renderer.update_scene(d, camera=cam, scene_option=_options(layer))
                images[pose, layer] = renderer.render().copy()
    return images


def side_by_side(images: dict, layer: str = "scene") -> np.ndarray:
    """The poses' views of one layer next to each other, in the order they were rendered."""
    poses = list(dict.fromkeys(pose for pose, _ in images))
    return np.concatenate([images[pose, layer] for pose in poses], axis=1)
