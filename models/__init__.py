"""servoforge.models: symbolic physics, parameter types and presets.

The public names below are re-exported lazily (PEP 562): ``import servoforge.models`` imports
no submodule, no CasADi and no matplotlib; a name's submodule is imported on first use.

- parameters: :func:`load_preset`, :func:`load_parameter_file`, :class:`ParameterSet` and the
  section dataclasses (:mod:`.params`, :mod:`.paramset`); errors: :class:`InputError`,
  :class:`ParameterError` (:mod:`.errors`);
- derivations (CasADi Functions): :func:`arm_functions` (:mod:`.arm`), :func:`joint_function`
  (:mod:`.joint`), the friction models (:mod:`.friction`), :func:`coupling_model`
  (:mod:`.coupling`), the plant (:mod:`.plant`: :func:`plant_function`, :func:`equilibrium`,
  :func:`linearize`, ``plant.simulate``), the n-axis chain (:mod:`.chain`) and robot files
  (:mod:`.robot`).
"""

from ._lazy import lazy_exports

_NAMES = {
    # parameters
    "ParameterSet": "paramset",
    "load_parameter_file": "paramset",
    "load_preset": "paramset",
    "list_presets": "paramset",
    "preset_path": "paramset",
    "require_units": "paramset",
    "Params": "params",
    "ArmParams": "params",
    "JointParams": "params",
    "GainParams": "params",
    "StribeckParams": "params",
    "LuGreParams": "params",
    "RigParams": "params",
    "DriveParams": "params",
    "VerifyParams": "params",
    "InputError": "errors",
    "ParameterError": "errors",
    # derivations
    "ArmExpressions": "arm",
    "arm_expressions": "arm",
    "arm_functions": "arm",
    "joint_function": "joint",
    "joint_state_space": "joint",
    "lugre_function": "friction",
    "lugre_steady_state_function": "friction",
    "stribeck_function": "friction",
    "coulomb_viscous_function": "friction",
    "static_coulomb_viscous_function": "friction",
    "karnopp_function": "friction",
    "CouplingModel": "coupling",
    "coupling_model": "coupling",
    "coupling_function": "coupling",
    "plant_function": "plant",
    "plant_jacobian_function": "plant",
    "plant_energy_function": "plant",
    "equilibrium": "plant",
    "linearize": "plant",
    "state_names": "plant",
    "integrate_ode": "integrate",
    "rk4": "integrate",
    "chain_functions": "chain",
    "chain_plant_function": "chain",
    "Robot": "robot",
    "load_robot": "robot",
    "robot_from_dh": "robot",
    "bundled_robot_path": "robot",
}
_SUBMODULES = (
    "arm",
    "chain",
    "coupling",
    "errors",
    "friction",
    "integrate",
    "joint",
    "outdir",
    "params",
    "paramset",
    "plant",
    "printer",
    "rig",
    "robot",
    "samples",
)

__all__, __getattr__, __dir__ = lazy_exports(__name__, _NAMES, _SUBMODULES)
