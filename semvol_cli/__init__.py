"""semvol: 3D skeletal pose and volumetric body shape from as few as two calibrated cameras."""

import os

__version__ = "0.1.0"

#: environment defaults set when the package is imported (before it imports torch), unless already set:
#: torch's OpenMP threads sleep as soon as a parallel region ends instead of spinning for the next one.
#: Spinning costs the CPU time of a core between every torch operation: on 2 cores, `load_trained` took 105
#: against 44 CPU ms and the default model's network 95 against 71 CPU ms/frame (docs/performance.md); an
#: idle machine loses no wall time to it either way. Without effect when torch was imported first.
ENVIRONMENT_DEFAULTS = {"OMP_WAIT_POLICY": "PASSIVE"}

for _name, _value in ENVIRONMENT_DEFAULTS.items():
    os.environ.setdefault(_name, _value)

__all__ = ["ENVIRONMENT_DEFAULTS", "__version__"]
