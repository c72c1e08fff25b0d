from glob import glob

from setuptools import find_packages, setup

package_name = 'mip_balance'

# The live view (mip run --foxglove, mip view) and MP4 animations; GIFs need only matplotlib.
VIEW = ['foxglove-sdk>=0.30', 'imageio-ffmpeg']
# mip sweep: the chunks run on Dask (in-process, a local cluster, or --scheduler); tqdm's
# progress bar.
SWEEP = ['dask[distributed]', 'tqdm']

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(include=['mip_control', 'mip_control.*', 'mip_sim', 'mip_sim.*']),
    data_files=[
        ('share/ament_index/resource_index/packages',
            ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config',
            glob('config/*.yaml') + glob('config/*.json') + glob('config/*.xml')),
    ],
    # Only what a ROS 2 install does not provide through rosdep is listed here
    # as a hard requirement. The ROS 2 wheels (rclpy and the messages) live in
    # the 'venv' extra, so `pip install` never puts a second rclpy over a real
    # ROS 2 install; `./dev.sh setup` asks for `.[venv,test]`.
    install_requires=[
        'setuptools',
        'numpy',
        'scipy',
        'control',
        # balance.law 'mpc': a law the parameter service may switch to at run time must not
        # hang on an optional extra; imported only by a controller that runs it (~0.3 s).
        # >= 1: the 1.0 API (SolverStatus, solve(raise_error=), 'polishing').
        'osqp>=1.0',
        'rosbags~=0.11.9',           # bags.writer.BagWriter.flush uses its storage internals
        'PyYAML',
        'matplotlib',
    ],
    extras_require={
        'venv': [
            'ros-jazzy-rclpy[fastrtps]',
            'ros-jazzy-sensor-msgs',
            'ros-jazzy-geometry-msgs',
            'ros-jazzy-nav-msgs',
            'ros-jazzy-std-srvs',
            'ros-jazzy-diagnostic-msgs',
            'ros-jazzy-rosgraph-msgs',
            'ros-jazzy-visualization-msgs',
        ],
        'view': VIEW,
        'sweep': SWEEP,
        'test': [
            'pytest',
            'pytest-xdist>=3.2',    # ./dev.sh test: the suite on 2 workers (worksteal)
            'colcon-core',
            'colcon-ros',
            'ros-jazzy-ament-package',
            *VIEW,
            *SWEEP,
            'websockets',       # the tests' Foxglove client
            'protobuf',         # ... decodes the protobuf channels with their schemas
            'hypothesis',       # generated messages against rclpy's serialisation
            'ruff',             # test/test_lint.py: lint as a test
        ],
        'profile': ['pyinstrument', 'py-spy'],   # profiling mip run, docs/speed.md
    },
    zip_safe=False,
    maintainer='mip_balance maintainers',
    maintainer_email='maintainers@users.noreply.mipbalance.example',
    keywords=['ROS', 'ROS 2', 'inverted pendulum', 'balancing robot'],
    description=(
        'Simulation and control of two-wheeled self-balancing robots.'
    ),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'plant_sim = mip_sim.plant_sim:main',
            'state_estimator = mip_control.ros.state_estimator_node:main',
            'balance_controller = mip_control.ros.balance_controller_node:main',
            'steering_controller = mip_control.ros.steering_controller_node:main',
            'mip = mip_control.cli.main:main',
        ],
    },
)
