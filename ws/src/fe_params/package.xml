<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fe_params</name>
  <version>0.2.0</version>
  <description>Structure to parameters: derivations (K, J, Rayleigh), consistency of the paper, frame and solid FE solvers, ANSYS import, and the twin fe commands.</description>
  <maintainer email="twin@example.org">Flexible-manipulator twin team</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>twin_common</exec_depend>
  <exec_depend>twin_description</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>gmsh</exec_depend>
  <exec_depend>python3-scikit-fem</exec_depend>
  <exec_depend>ansys-mapdl-reader</exec_depend>
  <exec_depend>python3-meshio</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
