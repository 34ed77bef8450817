from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'firefleet'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={PACKAGE: ['scenarios/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/scenarios', glob('firefleet/scenarios/*.yaml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='firefleet maintainers',
    maintainer_email='firefleet@example.org',
    description=('The firefleet command line: scenarios, batch simulation, studies, missions '
                 'and benchmarks.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'firefleet = firefleet.cli:main',
            'mission_monitor = firefleet.mission_monitor:main',
        ],
    },
)
