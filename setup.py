"""ament_python / pip build script for vsa_cubebot_control."""
from pathlib import Path

from setuptools import Extension, find_packages, setup

PACKAGE = 'vsa_cubebot_control'
HERE = Path(__file__).resolve().parent

#: Node executables: ``ros2 run vsa_cubebot_control <name>`` finds them under lib/<pkg>.
NODES = (
    'trajectory_planner',
    'stiffness_optimizer',
    'preset_lookup',
    'module_bridge',
    'state_publisher',
    'drawing_markers',
    'servo_markers',
    'vsa_cube_sim',
    'cartesian_stiffness_servo',
    'torque_arm_sim',
)


def _share_tree(folder: str) -> list:
    """data_files entries installing ``folder`` under share/<pkg>/, keeping sub-folders."""
    entries = {}
    for path in sorted((HERE / folder).rglob('*')):
        if path.is_file() and '__pycache__' not in path.parts:
            rel = path.relative_to(HERE)
            entries.setdefault(str(Path('share', PACKAGE, rel.parent)), []).append(str(rel))
    return sorted(entries.items())


#: The servo's compiled cycle (vsa_cubebot_control/servo/kernel.py drives it). Optional: without a C
#: compiler or Python headers the build goes on and the servo runs its pure-Python path.
SERVO_KERNEL = Extension(f'{PACKAGE}.servo._servo_kernel', [f'{PACKAGE}/servo/_servo_kernel.c'],
                         extra_compile_args=['-O2', '-fno-fast-math'], optional=True)
#: The simulated arm's compiled physics step (sim/torque_arm.py uses it where built), optional too.
SIM_KERNEL = Extension(f'{PACKAGE}.sim._torque_arm_kernel', [f'{PACKAGE}/sim/_torque_arm_kernel.c'],
                       extra_compile_args=['-O2', '-fno-fast-math'], optional=True)


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        *_share_tree('config'),
        *_share_tree('launch'),
        *_share_tree('msg_docs'),
    ],
    # On ROS 2 machines rosdep installs the dependencies named in package.xml; elsewhere
    # `pip install -r requirements.txt` (the Makefile does it) or the `embedded` extra.
    install_requires=['setuptools'],
    extras_require={
        'embedded': [line.split('#')[0].strip()
                     for line in (HERE / 'requirements.txt').read_text().splitlines()
                     if line.split('#')[0].strip()],
    },
    ext_modules=[SERVO_KERNEL, SIM_KERNEL],
    zip_safe=False,
    maintainer='vsa_cubebot_control maintainers',
    maintainer_email='maintainers@vsa-cubebot-control.invalid',
    description='Feed-forward stiffness control: VSA-CubeBot pipeline and NIST Cartesian stiffness servo',
    license='Apache-2.0',
    python_requires='>=3.10',
    entry_points={
        'console_scripts': [
            'vsa-cubebot = vsa_cubebot_control.cli:main',
            *(f'{name} = {PACKAGE}.nodes.{name}:main' for name in NODES),
        ],
    },
)
