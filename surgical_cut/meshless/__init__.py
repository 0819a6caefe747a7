"""Meshless elastic body (Müller et al. 2004 MLS phyxels) on Warp: Model / State / Solver,
and the ``ElasticBody`` that owns them."""

from .body import ElasticBody
from .implicit import ImplicitSolver
from .model import Model, State
from .sampling import PhyxelSamples, sample_phyxels
from .solver import Control, Solver, Substepper, SubstepStats

__all__ = ["ElasticBody", "Model", "State", "Solver", "ImplicitSolver", "Control", "Substepper",
           "SubstepStats", "PhyxelSamples", "sample_phyxels"]
