"""Meshless elastic body (Müller et al. 2004 MLS phyxels) on Warp: Model / State / Solver,
and the ``ElasticBody`` that owns them."""

from .body import ElasticBody
from .control import Control
from .explicit.solver import Solver
from .implicit.solver import ImplicitSolver
from .model import Model, State
from .sampling import PhyxelSamples, sample_phyxels
from .substepper import Substepper, SubstepStats

__all__ = ["ElasticBody", "Model", "State", "Solver", "ImplicitSolver", "Control", "Substepper",
           "SubstepStats", "PhyxelSamples", "sample_phyxels"]
