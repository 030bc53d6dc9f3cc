"""The arm as a person sees it: MuJoCo's offscreen renderer (EGL) at the rest and at the goal pose.

MuJoCo picks its OpenGL backend when it is first imported, and this test process imported it long ago,
so the views are rendered in a subprocess (``hydroarc render``, ``MUJOCO_GL=egl`` unless set). When
no GL context can be made the tests skip, saying why; on a machine with EGL (Mesa) they run.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
EXIT_NO_GL = 3              # hydroarc render: no OpenGL context
SIZE = (320, 240)           # [px]
MIN_STD = 15.0              # [grey levels] a blank or flat image has less spread
MIN_CONTENT = 0.2           # share of pixels that differ from the most common colour (the sky)
COLOUR_TOLERANCE = 30       # [grey levels] per channel, for "same colour"
MIN_POSE_CHANGE = 0.03      # share of pixels that change between the rest and the goal pose
MIN_CYLINDER_PIXELS = 300   # of each pose's cylinders-only view (the three cylinders)
MIN_CYLINDERS_SEEN = 0.5    # share of the cylinders' pixels that show blue in the whole scene (not hidden)
MIN_BLUE = 0.8              # share of the cylinders-only pixels that are blue (the rest: anti-aliased edges)
MAX_IMAGE_BYTES = 300_000   # committed pictures stay small


def content_share(img: np.ndarray) -> float:
    """Share of pixels that differ from the image's most common colour by more than COLOUR_TOLERANCE."""
    flat = img.reshape(-1, 3).astype(int)
    colours, counts = np.unique(flat, axis=0, return_counts=True)
    mode = colours[np.argmax(counts)]
    return float(np.mean(np.any(np.abs(flat - mode) > COLOUR_TOLERANCE, axis=1)))


def blank_reason(img: np.ndarray) -> str | None:
    """Why the image looks blank (None when it does not): too flat, or almost all one colour."""
    std = float(img.std())
    if std < MIN_STD:
        return f"pixel standard deviation {std:.1f} < {MIN_STD}"
    share = content_share(img)
    if share < MIN_CONTENT:
        return f"only {share:.1%} of the pixels differ from the background"
    return None


def changed_share(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(np.any(np.abs(a.astype(int) - b.astype(int)) > COLOUR_TOLERANCE, axis=-1)))


def bluish(img: np.ndarray) -> np.ndarray:
    """Pixels whose blue channel leads (the cylinders are blue tendons; links orange, floor grey-blue)."""
    r, g, b = (img[..., k].astype(int) for k in range(3))
    return (b > r + 40) & (b > g + 40)


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    out = tmp_path_factory.mktemp("look") / "views.npz"
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    proc = subprocess.run([sys.executable, "-m", "hydroarc_mj.cli", "render", "--npz", str(out), "--size",
                           f"{SIZE[0]}x{SIZE[1]}"], env=env, capture_output=True, text=True, timeout=300)
    if proc.returncode == EXIT_NO_GL:
        pytest.skip(f"no OpenGL context for offscreen rendering here: {proc.stderr.strip()}")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    with np.load(out) as z:
        return {key: z[key] for key in z.files}


def test_every_view_is_rendered(views):
    assert sorted(views) == sorted(f"{pose}_{layer}" for pose in ("rest", "goal") for layer in ("scene", "cylinders"))
    for key, img in views.items():
        assert img.shape == (SIZE[1], SIZE[0], 3) and img.dtype == np.uint8, key


@pytest.mark.parametrize("pose", ["rest", "goal"])
def test_the_scene_is_not_blank(views, pose):
    assert blank_reason(views[f"{pose}_scene"]) is None, blank_reason(views[f"{pose}_scene"])


def test_the_blank_check_catches_blank_images(views):
    black = np.zeros((SIZE[1], SIZE[0], 3), np.uint8)
    assert blank_reason(black) is not None
    assert blank_reason(np.full_like(black, 128)) is not None
    almost_empty = black.copy()
    almost_empty[:10, :10] = 255   # a few bright pixels on black: spread, but no content
    assert blank_reason(almost_empty) is not None
    assert blank_reason(views["rest_scene"]) is None


def test_rest_and_goal_differ(views):
    assert changed_share(views["rest_scene"], views["goal_scene"]) > MIN_POSE_CHANGE
    assert changed_share(views["rest_cylinders"], views["goal_cylinders"]) > 0
    assert changed_share(views["rest_scene"], views["rest_scene"]) == 0


@pytest.mark.parametrize("pose", ["rest", "goal"])
def test_the_cylinders_are_drawn_and_in_sight(views, pose):
    alone = views[f"{pose}_cylinders"]
    cylinder = np.any(alone > COLOUR_TOLERANCE, axis=-1)   # on the black of an empty scene
    assert cylinder.sum() > MIN_CYLINDER_PIXELS, f"{cylinder.sum()} cylinder pixels"
    assert bluish(alone)[cylinder].mean() > MIN_BLUE, "the cylinders are the blue tendons"
    seen = bluish(views[f"{pose}_scene"])[cylinder].mean()
    assert seen > MIN_CYLINDERS_SEEN, f"only {seen:.0%} of the cylinders' pixels show in the scene"


def test_readme_pictures_exist_and_are_small():
    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", README.read_text())
    assert "docs/arm.png" in pictures and "docs/replay.png" in pictures
    for rel in pictures:
        path = ROOT / rel
        assert path.is_file(), rel
        assert path.stat().st_size < MAX_IMAGE_BYTES, f"{rel}: {path.stat().st_size} bytes"
