"""The benchmark suite (``python -m bench suite``, what ``scripts/bench`` runs): ``runner``
measures into ``docs/results/benchmarks-*.json``, ``report`` draws ``docs/benchmarks.md``
and its charts from them; what both read (the configurations, the paper's figures, where
the results lie) is in ``points``. ``surface_listener`` is the second process of the
publishing cost."""
