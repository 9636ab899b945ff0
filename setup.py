"""Packaging for rotor_impact_sim: an ament_python package that also installs with plain pip."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'rotor_impact_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    # rclpy and the message packages are deliberately not listed: on a ROS machine they come
    # from the ROS installation, on a pip-only machine from requirements-ros.txt (see README).
    install_requires=['numpy>=1.24', 'scipy>=1.10', 'numba>=0.58', 'PyYAML>=6'],
    extras_require={
        'test': ['pytest>=7', 'flake8>=6', 'pydocstyle>=6'],
    },
    zip_safe=True,
    maintainer='rotor_impact_sim maintainers',
    maintainer_email='maintainers@rotor-impact-sim.org',
    description='Digital twin of an unbalanced rotor on a vibrating baseplate with an impact damper.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'simulator = rotor_impact_sim.simulator_node:main',
            'rotor-impact-twin = rotor_impact_sim.twin:main',
            'rotor-impact-bench = rotor_impact_sim.benchmark:main',
        ],
    },
)
