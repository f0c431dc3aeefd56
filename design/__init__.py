"""servoforge.design: everything computed from the models (MFC, interpolator, friction).

The public names below are re-exported lazily (PEP 562): ``import servoforge.design`` imports
no submodule; a name's submodule is imported on first use (the plot modules, and so
matplotlib, only when asked for).

- MFC (:mod:`.mfc`): :func:`design_mfc`, :func:`discrete_controller`,
  :func:`continuous_controller`, :func:`tune`; the Sec. 3.5 closed loop
  (:mod:`.mfc.simulation`): :func:`run_case`, :data:`CASES`, :func:`simulate_closed_loop`,
  :func:`spot_weld_command`, :func:`metrics_table`; robustness (:mod:`.mfc.analysis`);
- interpolation (:mod:`.interp`, :mod:`.interp_io`, :mod:`.ptc`, :mod:`.spline`);
- friction: compensation (:mod:`.friction_comp`), the LuGre demos (:mod:`.lugre_demo`), the
  Sec. 4.4 experiments (:mod:`.sec44`).
"""

from ..models._lazy import lazy_exports

_NAMES = {
    # MFC design and controllers
    "MFCDesign": "mfc",
    "LinkDesign": "mfc",
    "design_mfc": "mfc",
    "DiscreteController": "mfc",
    "discrete_controller": "mfc",
    "ContinuousController": "mfc",
    "continuous_controller": "mfc",
    "TuneOptions": "mfc",
    "TuneResult": "mfc",
    "tune": "mfc",
    # the closed loop on the nonlinear plant (Sec. 3.5)
    "CASES": "mfc.simulation",
    "CaseResult": "mfc.simulation",
    "Command": "mfc.simulation",
    "SimOptions": "mfc.simulation",
    "SimResult": "mfc.simulation",
    "metrics_table": "mfc.simulation",
    "run_case": "mfc.simulation",
    "simulate_closed_loop": "mfc.simulation",
    "simulate_continuous": "mfc.simulation",
    "spot_weld_command": "mfc.simulation",
    "RobustnessGrid": "mfc.analysis",
    "robustness_grid": "mfc.analysis",
    "spectral_radius": "mfc.analysis",
    "bode_data": "mfc.analysis",
    # interpolation
    "InterpConfig": "interp",
    "InterpResult": "interp",
    "build_stream": "interp",
    "interpolate": "interp",
    "PointsFile": "interp_io",
    "read_points": "interp_io",
    "write_trajectory": "interp_io",
    "PTCConfig": "ptc",
    "PTCResult": "ptc",
    "derive_ptc": "ptc",
    "simulate_ptc": "ptc",
    "spline_interpolate": "spline",
    # friction
    "FrictionCompensation": "friction_comp",
    "friction_comp_function": "friction_comp",
}
_SUBMODULES = (
    "friction_comp",
    "interp",
    "interp_batch",
    "interp_io",
    "interp_plots",
    "interp_study",
    "lugre_demo",
    "lugre_plots",
    "mfc",
    "ptc",
    "sec44",
    "sec44_plots",
    "spline",
)

__all__, __getattr__, __dir__ = lazy_exports(__name__, _NAMES, _SUBMODULES)
