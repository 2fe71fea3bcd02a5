from glob import glob

from setuptools import find_packages, setup

package_name = 'aitsm_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        # the model files of the model-file arms, where their params files expect them
        ('share/' + package_name + '/config/models', glob('config/models/*.xml')),
        ('share/' + package_name + '/config/models/panda', glob('config/models/panda/*')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='aitsm_control maintainers',
    maintainer_email='maintainers@aitsm-control.invalid',
    description='TDE-AITSM control of cable-driven manipulators (Wang et al. 2018).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'controller = aitsm_control.nodes.controller:main',
            'simulator = aitsm_control.nodes.simulator:main',
            'trial = aitsm_control.trials.trial:main',
            'recorder = aitsm_control.nodes.recorder:main',
            'report = aitsm_control.trials.report_cli:main',
            'goto = aitsm_control.nodes.goto:main',
            'tune = aitsm_control.tuning.cli:main',
            'identify = aitsm_control.identification.cli:main',
        ],
    },
)
