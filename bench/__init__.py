"""Benchmarks (not tests), grouped by what they measure; each writes its table into
``docs/results/``, and ``docs/benchmarks.md`` (the suite's report) is the entry to them.

- ``speed``: frame time and its parts (cutting frames by stage, kernels, launches and
  read-backs, the meshless substep, the splitting cubes, encoders, end-to-end latency);
- ``convergence``: CG iterations of the implicit solver's preconditioners;
- ``accuracy``: against references (scikit-fem, on TetGen meshes of cut shapes too,
  manifold3d, Embree), and where the meshless cantilever's error comes from;
- ``peers``: against another solver a user could pick (Newton);
- ``robustness``: what must not break or lose anything: the pose decoders fuzzed, random
  blade paths in bulk, the recorder under load, a 10-minute soak;
- ``suite``: the benchmark suite and its report (``scripts/bench``);
- ``checks``: pass/fail checks on a GPU machine.

Shared by all: ``scenes`` (frame and pose rates, the scenes, the scripted tool, the goals)
and ``machine`` (the machine's description, the results folder, progress).
Run one by name: ``python -m bench <name> [args]``; ``python -m bench`` lists them.
"""
