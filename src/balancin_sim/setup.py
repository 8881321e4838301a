"""Build script of the balancin_sim ament_python package."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'balancin_sim'

setup(
    name=PACKAGE,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    package_data={PACKAGE: ['*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='balancin maintainers',
    maintainer_email='maintainers@balancin.invalid',
    description=(
        'Seesaw (balancin) one-degree-of-freedom multirotor simulator: physics, PID '
        'controller, reference profiles and the ground-truth node.'
    ),
    license='Apache-2.0',
    # extras_require: setuptools >= 72 ignores the old test-requirements keyword, and
    # colcon test would then run nothing.
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': ['balancin_sim_node = balancin_sim.node:main'],
    },
)
