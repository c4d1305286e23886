"""acms-fmu: the coupled Euler-Lagrange model of an aerial continuum manipulation system.

>>> from acms_fmu import ACMSModel
>>> model = ACMSModel()            # default parameters (see acms_fmu.params)
>>> round(model.total_mass, 3)
3.497
"""
from .actuation import Actuation
from .dynamics import ACMSModel
from .params import ACMSParams, ParameterError
from .plant import IntegratorSettings, Plant

__all__ = ["ACMSModel", "ACMSParams", "Actuation", "IntegratorSettings", "ParameterError", "Plant"]
__version__ = "0.1.0"
