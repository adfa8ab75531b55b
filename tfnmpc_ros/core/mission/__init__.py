"""Missions: the ROS-free closed loop (closed_loop), survey legs (survey) and their line heading chosen
by the flyability verdict (verdict, heading), the map-frame leg adapter (leg) and every run metric
(metrics, survey_metrics).

May import: core.params, core.terrain, core.vehicle, core.guidance, numpy, scipy.
"""
