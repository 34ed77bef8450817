"""charger_planner: safe paths to the charging region (OMPL) and the energy to follow them.

``planner`` holds the planner core (plain Python, no ROS): the barrier field, one plan, and
the per-drone replanning policy. The energy P along a path and its gradient live with the
controller's energy barrier (``uav_density_controller.energy.path_energy``).
"""
