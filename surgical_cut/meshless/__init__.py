"""Meshless elastic body (Müller et al. 2004 MLS phyxels) on Warp: Model / State / Solver."""

from .coupling import NodeCoupling
from .implicit import ImplicitSolver
from .model import Model, State
from .sampling import PhyxelSamples, sample_phyxels
from .solver import Control, Solver, Substepper, SubstepStats

__all__ = ["Model", "State", "Solver", "ImplicitSolver", "Control", "Substepper", "SubstepStats",
           "NodeCoupling", "PhyxelSamples", "sample_phyxels"]
