"""The controller contract under the import path plugins have used since the first release: the
same objects as :mod:`hydroarc_mj.control.controller` (where they are defined)."""

from hydroarc_mj.control.controller import Controller, Gain, Kernel, Measurement, NominalModel, OpenLoop, no_theta

__all__ = ["Controller", "Gain", "Kernel", "Measurement", "NominalModel", "OpenLoop", "no_theta"]
