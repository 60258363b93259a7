from setuptools import find_packages, setup

package_name = 'twin_examples'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'README.md']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Flexible-manipulator twin team',
    maintainer_email='twin@example.org',
    description='Templates to copy: your own controller node against the twin.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'pd_gravity_node = twin_examples.pd_gravity_node:main',
        ],
    },
)
