"""The ROS-free core: numpy, scipy, CasADi and file readers only (no rclpy, no plotting).

Packages, from the bottom up; each may import only those before it:
  params    every setting, in frozen validated dataclasses (one module per concern)
  terrain   DEM reading, the path profile and its cosine-series fit (eq 9-13), the clearance floor
  vehicle   the paper's point mass (eq 16-19, 29), the aerodynamic truth model (eq 1-8), wind, exact
            thrust limits, the fine-step simulator
  guidance  the NMPC transcription and solvers (eq 24-34), the whole-path optimum and plan, the
            fallback state machine
  mission   the closed loop, survey legs and the map-frame leg adapter, run metrics
"""
