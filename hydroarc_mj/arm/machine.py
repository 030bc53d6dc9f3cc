"""A machine: an MJCF (its rigid body) and the hydraulics file with the same stem beside it.

hydroarc ships two (:data:`SHIPPED`): the paper's arm (``mjcf/arm.xml`` + ``mjcf/arm.toml``) and a
full-size excavator (``mjcf/excavator.xml`` + ``mjcf/excavator.toml``). A user's own machine is the
path of its MJCF. :func:`load_machine` takes either and returns a :class:`Machine`: its files, its
hydraulic actuators and the joints they drive (read from the compiled MJCF, nothing assumed but the
conventions of docs/machines.md), its rest pose and plant step. An MJCF ``<stem>_scene.xml`` beside the
machine's (a floor, lights and cameras around it) is what the plant compiles where it exists.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from hydroarc_mj.arm import callbacks
from hydroarc_mj.arm.assets import HOME_KEY, MJCF_DIR
from hydroarc_mj.arm.hydraulics_file import hydraulics_file, read_bounds
from hydroarc_mj.arm.model import ModelIds, build_model
from hydroarc_mj.arm.params import ArmParams

DEFAULT_MACHINE = "arm"


def shipped() -> dict[str, Path]:
    """The machines hydroarc ships, by name: every ``mjcf/<name>.xml`` with its ``<name>.toml`` beside it."""
    return {p.stem: p for p in sorted(MJCF_DIR.glob("*.xml")) if hydraulics_file(p).is_file()}


@dataclass(frozen=True)
class Machine:
    """A machine's files and what hydroarc reads from its MJCF (in the order of its hydraulic actuators)."""

    name: str                     # the MJCF's stem
    xml: Path                     # the MJCF
    scene: Path                   # what the plant compiles: <stem>_scene.xml beside it, else the MJCF
    hydraulics: Path              # the hydraulics file (TOML, same stem)
    actuators: tuple[str, ...]    # the hydraulic actuators
    kinds: tuple[str, ...]        # "cylinder" or "motor", per actuator
    joints: tuple[str, ...]       # the joint each actuator drives (the machine's joints, in this order)
    joint_range: np.ndarray       # (n, 2) [rad]
    home: tuple[float, ...]       # the rest pose: <key name="home">, at the joints [rad]
    timestep: float               # the MJCF's plant step [s]

    @property
    def n(self) -> int:
        return len(self.joints)

    @property
    def shipped(self) -> bool:
        return shipped().get(self.name) == self.xml

    def params(self, **overrides) -> ArmParams:
        """The hydraulic parameters of its file (keyword arguments override single fields)."""
        return ArmParams.from_file(self.hydraulics, **overrides)

    def bounds(self) -> dict:
        """The bounds the adaptive controllers may assume (the hydraulics file's ``[bounds]``): payload_max
        [kg], disturbance_max [N m], coulomb_max [N], viscous_max [N s/m]."""
        return read_bounds(self.hydraulics)

    def build(self, params: ArmParams | None = None, payload: float = 0.0,
              timestep: float | None = None, integrator: str | None = None) -> mujoco.MjModel:
        """Its compiled model with the hydraulic parameters (default: its file's) and the payload written in, at
        the plant step and integrator given (default: the MJCF's)."""
        return build_model(self.params() if params is None else params, payload=payload, xml_path=self.scene,
                           timestep=timestep, integrator=integrator)

    def label(self) -> str:
        """The name tables and messages use: a shipped machine's name, else the MJCF's path."""
        return self.name if self.shipped else str(self.xml)


def load_machine(machine: str | Path | Machine | None = None) -> Machine:
    """A :class:`Machine` from a shipped machine's name ("arm", "excavator"), the path of an MJCF (its
    hydraulics file the TOML with its stem beside it), or a Machine (returned as it is); None: the paper arm.

    A name that is neither a shipped machine nor an existing file is a ValueError listing the shipped ones.
    """
    if isinstance(machine, Machine):
        return machine
    if machine is None:
        machine = DEFAULT_MACHINE
    known = shipped()
    if isinstance(machine, str) and machine in known:
        path = known[machine]
    else:
        path = Path(machine).expanduser()
        if path.suffix != ".xml" or not path.is_file():
            raise ValueError(f"machine {str(machine)!r} is neither a shipped machine {sorted(known)} nor an MJCF file "
                             f"(a path ending in .xml, its hydraulics file the .toml beside it)")
    return _load(path.resolve())


@functools.lru_cache(maxsize=32)
def _load(xml: Path) -> Machine:
    toml = hydraulics_file(xml)
    if not toml.is_file():
        raise ValueError(f"machine {xml}: no hydraulics file {toml.name} beside it (docs/machines.md)")
    scene = xml.with_name(f"{xml.stem}_scene.xml")
    try:
        with callbacks.for_compile():
            m = mujoco.MjModel.from_xml_path(str(xml))
        ids = ModelIds(m, sensors=False)
    except ValueError as exc:
        raise ValueError(f"machine {xml.name}: {exc}") from None
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, HOME_KEY)
    if key < 0:
        raise ValueError(f'machine {xml.name}: no keyframe <key name="{HOME_KEY}"> (the rest pose)')
    home = tuple(float(v) for v in m.key_qpos[key][ids.qpos])
    return Machine(xml.stem, xml, scene if scene.is_file() else xml, toml, ids.actuator_names, ids.kinds,
                   ids.joint_names, m.jnt_range[ids.joints].copy(), home, float(m.opt.timestep))
