"""Figures shared by bag reports and the applications (matplotlib, Agg backend).

May import: core.
"""
