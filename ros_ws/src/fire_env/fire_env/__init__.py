"""fire_env: the wildfire temperature–fuel field, the world grid and the scenario sections.

Plain Python (numpy); no ROS import. ``grid`` holds the geometry every package uses,
``fire_model`` the PDE, ``regions`` the sets D, A, F and the fire metrics, ``params`` the
validated-parameter helpers shared by every package's scenario section.
"""
