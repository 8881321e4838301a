"""Build script of the balancin_bringup ament_python package."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'balancin_bringup'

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
        'Tools of the balancin graph: launcher, rosbag2 MCAP recorder and player, report,'
        ' demo and the Allan deviation CLI.'
    ),
    license='Apache-2.0',
    # extras_require: setuptools >= 72 ignores the old test-requirements keyword, and
    # colcon test would then run nothing.
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'balancin_launch = balancin_bringup.launcher:main',
            'balancin_record = balancin_bringup.recorder:main',
            'balancin_play = balancin_bringup.player:main',
            'balancin_report = balancin_bringup.report:main',
            'balancin_demo = balancin_bringup.demo:main',
            'balancin_allan = balancin_bringup.allan_tool:main',
            'balancin_foxglove = balancin_bringup.foxglove_bridge:main',
        ],
        # the balancin_score fixture: score your own estimator node in a test
        'pytest11': ['balancin_score = balancin_bringup.scoring'],
    },
)
