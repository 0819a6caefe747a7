"""Convergence: CG iterations of the implicit solver under other preconditioners."""
