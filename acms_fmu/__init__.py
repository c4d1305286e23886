"""acms-fmu: the coupled Euler-Lagrange model of an aerial continuum manipulation system.

>>> from acms_fmu import ACMSModel
>>> model = ACMSModel()            # default parameters (see acms_fmu.model.params)
>>> round(model.total_mass, 3)
3.497

The layers, each a subpackage that imports only the ones above it:

- ``acms_fmu.model``: parameters, compiled kernels, kinematics, dynamics, actuation, the plant
- ``acms_fmu.control``: thrust and tendon allocation, the adaptive sliding mode controller,
  reference trajectories, and the interfaces your own controller or trajectory implements
- ``acms_fmu.fmu``: the FMI slaves over model and control, and the FMU build
- ``acms_fmu.cosim``: the fmpy co-simulation master and the SSP
- ``acms_fmu.sim``: scenarios, in-process simulation, reproduction of the paper, reports
- ``acms_fmu.bridge``: MAVLink (PX4's simulator API, a ground-station link)
- ``acms_fmu.cli``: the ``acms`` command

Importing this package loads nothing else: the names below are imported on first use, so
``import acms_fmu`` neither compiles nor loads numba.
"""
from importlib import import_module

__version__ = "0.1.0"

_EXPORTS = {
    "ACMSModel": ".model.dynamics", "make_model": ".model.factory", "ACMSParams": ".model.params", "Actuation": ".model.actuation",
    "IntegratorSettings": ".model.plant", "ParameterError": ".model.params", "Plant": ".model.plant",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(import_module(_EXPORTS[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
