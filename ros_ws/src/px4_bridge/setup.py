from setuptools import find_packages, setup

PACKAGE = 'px4_bridge'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='firefleet maintainers',
    maintainer_email='firefleet@example.org',
    description=('MAVLink offboard bridge between the density controller and PX4 autopilots '
                 'or SITL.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim_vehicle = px4_bridge.sim_vehicle:main',
            'bridge_node = px4_bridge.bridge_node:main',
            'px4_sim_node = px4_bridge.px4_sim_node:main',
        ],
    },
)
