from setuptools import find_packages, setup

PACKAGE = 'ground_station'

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
    description='Ground station: the mission map and time series in rerun, and PNG snapshots.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'ground_station = ground_station.node:main',
        ],
    },
)
