"""ament_python package uosc_ros (ROS 2 Jazzy).

The ROS 2 Python packages (rclpy, message packages) are not in ``install_requires``: a
ROS install provides them through package.xml and rosdep; the pip-only set-up installs
them from ``requirements-ros.txt``.
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'uosc_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
        ('share/' + PACKAGE + '/config/scenarios', glob('config/scenarios/*.yaml')),
        ('share/' + PACKAGE + '/urdf', glob('urdf/*.urdf')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
    ],
    python_requires='>=3.10',
    install_requires=[
        'setuptools',
        'numpy>=1.26',
        'scipy>=1.11',
        'pin>=3.0',
        'proxsuite>=0.6',
        'daqp>=0.11',  # its Model API with soft constraints (the dynamics QP)
        'crocoddyl>=3.2',  # the fault plan of dynamics_qp (box-FDDP)
        'qpsolvers>=4.3',
        'pybullet>=3.2.6',
        'pyyaml>=6',
        'matplotlib>=3.8',
        'tqdm>=4.66',
        'psutil>=5.9',
        'numba>=0.59',
        'mcap>=1.6',  # the recorder's MCAP files
        'mcap-ros2-support>=0.6',  # their ROS 2 (CDR) encoding, without rclpy
    ],
    extras_require={
        # Grids on a Dask cluster (uosc_ros.experiments.execution); pip only: Jazzy's rosdep
        # has no key for Dask, so package.xml does not list it (test_package_xml.py).
        'cluster': ['dask[distributed]>=2024.1'],
    },
    zip_safe=True,
    maintainer='uosc_ros maintainers',
    maintainer_email='uosc-ros@example.com',
    description='Fault-tolerant operational space control with un-actuated joints',
    license='BSD-3-Clause',
    entry_points={
        'console_scripts': [
            'controller = uosc_ros.nodes.controller_node:main',
            'emulator = uosc_ros.nodes.emulator_node:main',
            'demo = uosc_ros.nodes.demo:main',
            'recorder = uosc_ros.nodes.recorder_node:main',
            'uosc-experiments = uosc_ros.experiments.__main__:main',
        ],
    },
)
