"""Running the closed loop under the import path of the first releases (``from hydroarc_mj.simulation
import run_case``): the same objects as :mod:`hydroarc_mj.run.build`, :mod:`hydroarc_mj.run.simulate`
and :mod:`hydroarc_mj.run.result`, where they are defined."""

from hydroarc_mj.run.build import run_case, run_scenario
from hydroarc_mj.run.result import RunResult
from hydroarc_mj.run.simulate import CONTROL_DT, simulate

__all__ = ["CONTROL_DT", "RunResult", "run_case", "run_scenario", "simulate"]
