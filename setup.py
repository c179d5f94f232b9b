"""ament_python package ptt_ros: `colcon build` installs it; `pip install -e .` for development."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'ptt_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, PACKAGE + '.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
        ('share/' + PACKAGE + '/weights', glob('weights/*')),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest', 'pytest-timeout', 'hypothesis']},
    zip_safe=True,
    maintainer='ptt_ros developers',
    maintainer_email='dev@ptt-ros.invalid',
    description='LiDAR registration with the Point Tree Transformer for ROS 2',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'register_node = ptt_ros.ros.node:main',
            'ptt = ptt_ros.cli:main',
        ],
    },
)
