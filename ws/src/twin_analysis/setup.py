from glob import glob

from setuptools import find_packages, setup

package_name = 'twin_analysis'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config/sweeps', glob('config/sweeps/*.yaml')),
        ('share/' + package_name + '/config/foxglove', glob('config/foxglove/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Flexible-manipulator twin team',
    maintainer_email='twin@example.org',
    description='Bags to results',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'twin = twin_analysis.cli:main',
        ],
    },
)
