from setuptools import find_packages, setup

package_name = 'twin_common'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'config/fastdds_loopback.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Flexible-manipulator twin team',
    maintainer_email='twin@example.org',
    description='Common base of the twin',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [],
    },
)
