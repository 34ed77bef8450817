"""uav_density_controller: the density-based CLF/CBF controllers (decentralized and centralized).

Empty so far: the controller core and its ROS node arrive with their own issues.
"""
