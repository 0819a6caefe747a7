"""The implicit integrator: one backward-Euler step a frame (``solver.py``, kernels in
``kernels.py``), solved by conjugate gradients (``cg.py``) preconditioned by block-Jacobi
and a coarse space of aggregates (``coarse.py``)."""
