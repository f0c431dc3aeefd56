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
"""
