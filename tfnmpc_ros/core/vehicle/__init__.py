"""Vehicle models: the paper's point mass (point_mass; eq 16-19, 29), the longitudinal truth model
(aero, longitudinal, wind; eq 1-8), the exact thrust limits (exact_limits) and the fine-step simulator.

May import: core.params, core.terrain, numpy, scipy, casadi.
"""
