from setuptools import find_packages, setup

PACKAGE = 'uav_density_controller'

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
    description=('Decentralized and centralized safe, energy-aware density controllers '
                 '(CLF/CBF quadratic programs) for firefighting quadcopters.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller_node = uav_density_controller.controller_node:main',
            'team_controller_node = uav_density_controller.team_controller_node:main',
        ],
    },
)
