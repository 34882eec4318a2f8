"""The CPG of Aljalbout et al.: its configuration and builder, rhythm analysis, the population code
between spikes and joint angles, raster plots."""
from .builder import CPG, CPGConfig, build_cpg

__all__ = ["CPG", "CPGConfig", "build_cpg"]
