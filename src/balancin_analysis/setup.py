"""Build script of the balancin_analysis ament_python package."""

from setuptools import find_packages, setup

PACKAGE = 'balancin_analysis'

setup(
    name=PACKAGE,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='balancin maintainers',
    maintainer_email='maintainers@balancin.invalid',
    description=('Offline analysis of the balancin filters: batch pipeline, Monte Carlo, Q/R map.'),
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'balancin_montecarlo = balancin_analysis.montecarlo:main',
            'balancin_qrmap = balancin_analysis.qrmap:main',
        ],
    },
)
