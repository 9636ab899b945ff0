"""Measurements: every benchmark, the middleware floor, the latency probe, the end-to-end run.

`rotor-impact-bench` and `python -m rotor_impact_sim.bench.<name>` run them; each prints
ratios measured in one run. May import: every folder but tools/. Must not import: tools/.
"""
