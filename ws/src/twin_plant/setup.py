from glob import glob

from setuptools import find_packages, setup

package_name = 'twin_plant'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Flexible-manipulator twin team',
    maintainer_email='twin@example.org',
    description='Flexible-joint plant',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_node = twin_plant.plant_node:main',
        ],
    },
)
