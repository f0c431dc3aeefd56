"""servoforge: servo control of flexible-joint robot arms on CasADi.

Subpackages (one-way dependencies: models <- design <- codegen; models <- identify):

- :mod:`servoforge.models`: symbolic physics, parameter types and presets.
- :mod:`servoforge.design`: everything computed from models (gains, observers, interpolator).
- :mod:`servoforge.identify`: experiment logs in, parameter sets out.
- :mod:`servoforge.codegen`: controller in, C out, and its verification.

This parent package holds only glue that imports several of them: the CLI
(:mod:`servoforge.cli`, :mod:`servoforge.commands`) and the ``check`` registry
(:mod:`servoforge.checks`). Importing it imports none of the subpackages.
"""

__version__ = "0.1.0"
