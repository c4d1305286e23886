"""acms-fmu: the coupled Euler-Lagrange model of an aerial continuum manipulation system.
May import model and sim, on first use of a name below; the layers are pyproject.toml's [tool.importlinter].

>>> from acms_fmu import ACMSModel
>>> model = ACMSModel()            # default parameters (see acms_fmu.model.params)
>>> round(model.total_mass, 3)
3.497

Importing this package loads nothing else: the names below are imported on first use, so
``import acms_fmu`` neither compiles nor loads numba.
"""

from importlib import import_module

__version__ = "0.1.0"

_EXPORTS = {
    "ACMSModel": ".model.dynamics",
    "make_model": ".model.factory",
    "ACMSParams": ".model.params",
    "Actuation": ".model.actuation",
    "IntegratorSettings": ".model.plant",
    "ParameterError": ".model.params",
    "Plant": ".model.plant",
    "run": ".sim.runs",
    "load_run": ".sim.runs",
    "Run": ".sim.runs",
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
