"""Applications: the `tfnmpc` command (cli), the ROS process launcher (launcher), survey missions
(survey_mission), campaigns (campaign) and the truth table (truth_table).

May import: everything below (bag, nodes, plots, core).
"""
