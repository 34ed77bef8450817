from setuptools import find_packages, setup

PACKAGE = 'charger_planner'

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
    description=('Safe paths to the charging region (OMPL RRT) and the energy needed to follow '
                 'them.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'planner_node = charger_planner.planner_node:main',
        ],
    },
)
