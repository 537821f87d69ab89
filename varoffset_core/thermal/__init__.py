"""Thermal evaluation of offsets: the paper's quality function Q with an inverse thermal optimiser.

Transient conduction (finite volumes, implicit Euler) in the part (polymer)
and the offset minus the part (steel); the design variables are patch
temperatures on the offset's outer boundary, both slit walls included;
L-BFGS-B with the adjoint gradient minimises Q (Equation (1) of the paper,
consistent reading: see ``quality``). Properties are constant and latent heat
is ignored (simplifications). See docs/thermal.md.
"""

from .optimize import Problem, ThermalResult, evaluate, optimise
from .params import POLYPROPYLENE, TOOL_STEEL, Material, ThermalParams, parse_section

__all__ = ["evaluate", "ThermalResult", "ThermalParams", "Material", "POLYPROPYLENE", "TOOL_STEEL", "Problem",
           "optimise", "parse_section"]
