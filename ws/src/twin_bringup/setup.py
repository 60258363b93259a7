from glob import glob

from setuptools import find_packages, setup

package_name = 'twin_bringup'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/scenarios', glob('config/scenarios/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Flexible-manipulator twin team',
    maintainer_email='twin@example.org',
    description='Graph launcher, node processes, scenarios, lockstep protocol.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'composed_node = twin_bringup.composed:main',
            'recorder_node = twin_bringup.recorder_node:main',
            'replay_node = twin_bringup.replay_node:main',
        ],
    },
)
