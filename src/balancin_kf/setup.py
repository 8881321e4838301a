"""Build script of the balancin_kf ament_python package."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'balancin_kf'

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
        'Tilt and gyro-bias Kalman filter (and complementary filter) for the seesaw, '
        'publishing REP-145 orientation, estimate, bias and diagnostics.'
    ),
    license='Apache-2.0',
    # extras_require: setuptools >= 72 ignores the old test-requirements keyword, and
    # colcon test would then run nothing.
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': ['balancin_kf_node = balancin_kf.node:main'],
    },
)
