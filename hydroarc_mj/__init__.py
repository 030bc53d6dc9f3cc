"""hydroarc_mj: hydraulic machines on MuJoCo, the controllers of Bu & Yao, and the tools to run,
compare and check them.

The package is in layers, each importing only those below it (docs/architecture.md)::

    cli -> verify -> experiments -> replay -> reports -> run -> control -> arm

The names most users need are here, imported when first used (importing the package loads neither
MuJoCo nor numba)::

    from hydroarc_mj import HydraulicArm, run_case
    r = run_case("load", "overparam")
    excavator = HydraulicArm(machine="excavator", payload=1500.0)
"""

from __future__ import annotations

import importlib

#: public name -> the module that defines it
PUBLIC = {
    "ArmDynamics": "hydroarc_mj.arm.dynamics",
    "ArmParams": "hydroarc_mj.arm.params",
    "JOINT_NAMES": "hydroarc_mj.arm.params",
    "default_params": "hydroarc_mj.arm.params",
    "HydraulicArm": "hydroarc_mj.arm.plant",
    "Machine": "hydroarc_mj.arm.machine",
    "load_machine": "hydroarc_mj.arm.machine",
    "SimulationDiverged": "hydroarc_mj.arm.plant",
    "Controller": "hydroarc_mj.control.controller",
    "Kernel": "hydroarc_mj.control.controller",
    "Measurement": "hydroarc_mj.control.controller",
    "NominalModel": "hydroarc_mj.control.controller",
    "RunResult": "hydroarc_mj.run.result",
    "Scenario": "hydroarc_mj.run.scenario",
    "load_scenario": "hydroarc_mj.run.scenario",
    "simulate": "hydroarc_mj.run.simulate",
    "run_case": "hydroarc_mj.run.build",
    "run_scenario": "hydroarc_mj.run.build",
}

__all__ = sorted(PUBLIC)


def __getattr__(name: str):
    module = PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'hydroarc_mj' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(PUBLIC))
