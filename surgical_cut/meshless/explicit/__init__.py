"""The explicit integrator: symplectic Euler substeps at the stability limit (``solver.py``)
and its kernels (``kernels.py``)."""
