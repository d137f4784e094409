"""nrd's controller core: predictors, Newton-Raphson flow, integral barrier functions, yaw.

Pure functions and small deterministic objects: numbers in, numbers out.
"""

from nrd.control.barriers import Barrier, TiltBarrier, barrier_box_report, box_barrier, box_limited_rate, icbf_correction
from nrd.control.linear_predictor import LinearPredictor
from nrd.control.model import C_OUTPUT, point_mass_dynamics, point_mass_jacobians
from nrd.control.nonlinear_predictor import NonlinearPredictor
from nrd.control.nr_flow import NRConfig, NRController, NRStep, make_predictor
from nrd.control.nr_plus import NR_PLUS_DEFAULTS, Measurement, NRPlus, NRPlusController, nr_plus_config
from nrd.control.reference_inputs import ReferenceInputs
from nrd.control.yaw import YawUnwrapper, yaw_error

__all__ = [
    "Barrier", "TiltBarrier", "barrier_box_report", "box_barrier", "box_limited_rate", "icbf_correction",
    "LinearPredictor", "NonlinearPredictor", "make_predictor",
    "C_OUTPUT", "point_mass_dynamics", "point_mass_jacobians",
    "NRConfig", "NRController", "NRStep", "YawUnwrapper", "yaw_error",
    "NRPlus", "NRPlusController", "Measurement", "NR_PLUS_DEFAULTS", "nr_plus_config", "ReferenceInputs",
]
