from glob import glob

from setuptools import find_packages, setup

package_name = 'twin_description'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/robots/panda', glob('robots/panda/*')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Flexible-manipulator twin team',
    maintainer_email='twin@example.org',
    description='The arm',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'description_node = twin_description.description_node:main',
        ],
    },
)
