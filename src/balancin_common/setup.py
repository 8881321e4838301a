"""Build script of the balancin_common ament_python package."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'balancin_common'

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
        'Shared ROS layer of the balancin graph: declarative parameters, guarded '
        'callbacks, QoS, loopback-only DDS defaults, the graph contract (topic and node '
        'names) and a pytest plugin for in-process node tests.'
    ),
    license='Apache-2.0',
    # extras_require: setuptools >= 72 ignores the old test-requirements keyword, and
    # colcon test would then run nothing.
    extras_require={'test': ['pytest']},
    entry_points={
        'pytest11': ['balancin = balancin_common.testing'],
    },
)
