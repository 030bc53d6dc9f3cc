"""Another machine than the paper arm in MuJoCo's offscreen renderer: the excavator from its camera
``machine``, and the free camera where a model has none of the named cameras."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import mujoco
import numpy as np
import pytest

from hydroarc_mj.arm.machine import load_machine
from hydroarc_mj.replay import look

SIZE = (240, 180)   # [px]
EXIT_NO_GL = 3
MIN_CONTENT = 0.2          # share of pixels that differ from the most common colour
MIN_POSE_CHANGE = 0.02     # share of pixels that change between the rest and the goal pose
COLOUR_TOLERANCE = 30


def test_the_excavator_is_seen_from_its_camera_at_rest_and_at_its_goal():
    excavator = load_machine("excavator")
    m = excavator.build()
    assert look.view_camera(m) == "machine"
    assert look.view_camera(load_machine("arm").build()) == "arm"   # the paper arm's, as before
    poses = look.machine_poses(excavator)
    assert poses["rest"] == excavator.home
    assert len(poses["goal"]) == 4 and poses["goal"] != poses["rest"]
    assert look.machine_poses(load_machine("arm")) == look.POSES
    with pytest.raises(ValueError, match="no camera 'arm'"):
        look.view_camera(m, "arm")


def test_a_model_without_those_cameras_gets_the_free_camera_at_its_size():
    m = mujoco.MjModel.from_xml_string("""<mujoco><statistic center="1 2 3" extent="10"/>
        <visual><global azimuth="30" elevation="-20"/></visual>
        <worldbody><geom type="sphere" size="1"/></worldbody></mujoco>""")
    cam = look.view_camera(m)
    assert isinstance(cam, mujoco.MjvCamera) and cam.type == mujoco.mjtCamera.mjCAMERA_FREE
    np.testing.assert_allclose(cam.lookat, [1, 2, 3])
    assert cam.distance == pytest.approx(15.0) and (cam.azimuth, cam.elevation) == (30.0, -20.0)


def content_share(img: np.ndarray) -> float:
    flat = img.reshape(-1, 3).astype(int)
    colours, counts = np.unique(flat, axis=0, return_counts=True)
    mode = colours[np.argmax(counts)]
    return float(np.mean(np.any(np.abs(flat - mode) > COLOUR_TOLERANCE, axis=1)))


def test_the_excavator_renders(tmp_path):
    """In a fresh process (MuJoCo picks its GL backend at import); skips where no GL context can be made."""
    out = tmp_path / "views.npz"
    code = textwrap.dedent(f"""
        import sys
        import numpy as np
        from hydroarc_mj.replay.look import NoGLContext, render_views
        try:
            images = render_views({SIZE[0]}, {SIZE[1]}, machine="excavator")
        except NoGLContext as exc:
            print(exc, file=sys.stderr)
            sys.exit({EXIT_NO_GL})
        np.savez({str(out)!r}, **{{f"{{p}}_{{layer}}": img for (p, layer), img in images.items()}})
    """)
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    if proc.returncode == EXIT_NO_GL:
        pytest.skip(f"no OpenGL context for offscreen rendering here: {proc.stderr.strip()}")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    with np.load(out) as z:
        views = {k: z[k] for k in z.files}
    assert sorted(views) == sorted(f"{p}_{layer}" for p in ("rest", "goal") for layer in look.LAYERS)
    for key in ("rest_scene", "goal_scene"):
        assert views[key].shape == (SIZE[1], SIZE[0], 3)
        assert content_share(views[key]) > MIN_CONTENT, key
    changed = np.mean(np.any(np.abs(views["rest_scene"].astype(int) - views["goal_scene"]) > COLOUR_TOLERANCE, -1))
    assert changed > MIN_POSE_CHANGE
    assert np.any(views["rest_cylinders"] > COLOUR_TOLERANCE), "the three cylinders are drawn"
