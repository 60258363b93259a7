"""``twin view``: the arm in 3D and its signals in the browser (viser, loopback only).

Pure cores: :mod:`.frames` (time series of what the view draws), :mod:`.bag_source` (those
series from a bag), :mod:`.scene` (link geometry and forward kinematics from the URDF).
Wiring: :mod:`.live_source` (rclpy subscriber in a background thread) and :mod:`.server`
(viser scene, GUI and plots).
"""
