"""servoforge.identify: friction experiment logs in, parameter sets out (thesis Sec. 4.3).

- :mod:`.manifest` - the TOML manifest: logs (paths/globs), experiment kinds, rig
  configurations, declared log formats.
- :mod:`.logs` - reading drive exports with their declared quirks; SI conversion; located
  validation errors.
- :mod:`.filters` - backward difference and the averaged forward/backward passes of Eqs.
  4.27-4.29.
- :mod:`.stribeck` - the friction-velocity map and its least-squares Eq. 4.3 fit.
- :mod:`.procedure` - one function per step of Sec. 4.3.4.
- :mod:`.report` - the whole procedure over a manifest: parameters, JSON report, comparison
  with a truth file; :mod:`.plots` - its figures.
- :mod:`.virtual_rig` - simulated experiments written as drive-export logs plus manifest.
- :mod:`.pipeline` - the one path from a manifest to a result: ``pipeline.run(manifest,
  method=..., model=...)`` (what ``servoforge identify`` calls); :mod:`.nls` - the NLS fit;
  :mod:`.fleet` - many manifests at once.

The public names below are re-exported lazily (PEP 562): ``import servoforge.identify``
imports no submodule; a name's submodule is imported on first use.
"""

from ..models._lazy import lazy_exports

_NAMES = {
    "IdentifyResult": "pipeline",
    "METHODS": "pipeline",
    "Manifest": "manifest",
    "load_manifest": "manifest",
    "Log": "logs",
    "read_log": "logs",
    "ProcedureResult": "report",
    "run_procedure": "report",
    "validate_manifest": "validation",
    "RigSettings": "virtual_rig",
    "write_rig_dataset": "virtual_rig",
    "NLSResult": "nls",
    "fit_nls": "nls",
    "Fleet": "fleet",
    "FleetResult": "fleet",
    "load_fleet": "fleet",
    "run_fleet": "fleet",
}
_SUBMODULES = (
    "closed_loop_axis",
    "filters",
    "fleet",
    "fleet_plots",
    "fleet_sim",
    "idim",
    "logs",
    "manifest",
    "nls",
    "pipeline",
    "plots",
    "procedure",
    "report",
    "stribeck",
    "validation",
    "virtual_rig",
)

__all__, __getattr__, __dir__ = lazy_exports(__name__, _NAMES, _SUBMODULES)
