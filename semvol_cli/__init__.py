"""semvol: 3D skeletal pose and volumetric body shape from as few as two calibrated cameras."""

__version__ = "0.1.0"

__all__ = ["__version__"]
