"""Model Following Control of the 2-link flexible-joint arm (thesis Secs. 3.3-3.5).

One module per role:

- :mod:`.gains`: FF, observer and FB gains from characteristic polynomials (Eqs. 3.46-3.48,
  3.64-3.67, 3.78-3.79);
- :mod:`.design`: :func:`design_mfc`, the design data of a parameter set;
- :mod:`.feedforward`: FF model, oscillation suppression, decoupling compensation (Sec. 3.3);
- :mod:`.observers`: disturbance observers, continuous and ZOH-exact discrete (Eq. 3.64);
- :mod:`.controllers`: the continuous and discrete controller Functions (Sec. 3.4);
- :mod:`.simulation`: closed loop on the nonlinear plant, the Sec. 3.5 cases and metrics;
- :mod:`.analysis`: linearized sampled loop, spectral radius over parameter errors, Bode data;
- :mod:`.nlink`: the n-axis MFC of a robot file (:func:`design_mfc_robot`,
  :func:`robot_controller`; issue 19), :mod:`.nlink_sim` its closed loop on the n-axis plant;
- :mod:`.tuning`: the design frequencies by optimization (:func:`tune`, ``servoforge tune``);
- :mod:`.plots`: figures (matplotlib; imported on demand, not here).

The names below are re-exported (the controller's public API); the simulation and analysis
functions are used from their modules.
"""

from .controllers import (
    DIAG_NAMES,
    N_CONT,
    STATE_SLICES,
    ContinuousController,
    DiscreteController,
    continuous_controller,
    discrete_controller,
)
from .design import (
    DEFAULT_POSE,
    DRIVE_SECTIONS,
    MFC_SECTIONS,
    LinkDesign,
    MFCDesign,
    design_mfc,
    require_sections,
)
from .feedforward import compensation_loop_matrix, ff_model_function, ff_open_loop_function
from .nlink import RobotController, RobotMFCDesign, design_mfc_robot, robot_controller
from .observers import discrete_observer
from .tuning import TuneOptions, TuneResult, tune

__all__ = [
    "DEFAULT_POSE",
    "LinkDesign",
    "MFCDesign",
    "design_mfc",
    "MFC_SECTIONS",
    "DRIVE_SECTIONS",
    "require_sections",
    "ContinuousController",
    "continuous_controller",
    "DiscreteController",
    "discrete_controller",
    "DIAG_NAMES",
    "N_CONT",
    "STATE_SLICES",
    "discrete_observer",
    "compensation_loop_matrix",
    "ff_model_function",
    "ff_open_loop_function",
    "TuneOptions",
    "TuneResult",
    "tune",
    "RobotMFCDesign",
    "RobotController",
    "design_mfc_robot",
    "robot_controller",
]
