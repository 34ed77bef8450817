from setuptools import find_packages, setup

PACKAGE = 'fire_env'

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
    description=('Wildfire temperature-fuel field (PDE), world grid geometry, scenario '
                 'parameter sections and the fire-field simulator node.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'fire_node = fire_env.fire_node:main',
        ],
    },
)
