"""Guidance: the OCP transcription (ocp; eq 24-34) and its solver back-ends (solvers), the
whole-path optimum (optimum) and path plan (plan), the trajectory record (trajectory), and the one
fallback state machine that decides what is flown each tick (fallback).

May import: core.params, core.terrain, core.vehicle, numpy, scipy, casadi.
"""
