"""Where the arm's model files are, and the facts the code reads from them without compiling.

The MJCF lives in the top-level ``mjcf/`` folder of the source tree and is shipped inside the package
as ``hydroarc_mj/mjcf/`` (pyproject's ``package-dir``), so the same code finds it in a checkout and in
an installed wheel. The scenario files (``scenarios/``: the paper's cases, examples) are shipped the
same way, as ``hydroarc_mj/scenarios/``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent.parent   # hydroarc_mj/


def _mjcf_dir() -> Path:
    for candidate in (PACKAGE_DIR / "mjcf", PACKAGE_DIR.parent / "mjcf"):
        if (candidate / "arm.xml").is_file():
            return candidate
    raise FileNotFoundError(f"the arm's MJCF (mjcf/arm.xml) is neither in {PACKAGE_DIR} nor beside it: "
                            "reinstall hydroarc")


def _scenario_dir() -> Path:
    for candidate in (PACKAGE_DIR / "scenarios", PACKAGE_DIR.parent / "scenarios"):
        if (candidate / "paper" / "no_load.toml").is_file():
            return candidate
    raise FileNotFoundError(f"the scenario files (scenarios/paper/*.toml) are neither in {PACKAGE_DIR} nor beside "
                            "it: reinstall hydroarc")


MJCF_DIR = _mjcf_dir()
SCENARIO_DIR = _scenario_dir()
ARM_XML = MJCF_DIR / "arm.xml"
SCENE_XML = MJCF_DIR / "arm_scene.xml"   # the paper arm with a floor, lights and cameras
HOME_KEY = "home"   # the keyframe holding the arm's rest pose
MAX_TIMESTEP = 0.01   # [s] the plant steps a model is built with: (0, MAX_TIMESTEP]

_ARM = ET.parse(ARM_XML).getroot()
#: the plant step of the MJCF [s] (the one source of it)
DEFAULT_TIMESTEP = float(_ARM.find("option").get("timestep"))
#: the rest pose (swing, boom, stick) [rad]: the MJCF's ``<key name="home">``
HOME_POSE = tuple(float(v) for v in _ARM.find(f"keyframe/key[@name='{HOME_KEY}']").get("qpos").split())
del _ARM
