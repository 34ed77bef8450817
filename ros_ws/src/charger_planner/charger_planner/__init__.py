"""charger_planner: safe paths to the charging region (OMPL) and the energy to follow them.

Empty so far: the planner core and its ROS node arrive with their own issue.
"""
