"""Pictures of the robot: geometry from the params file, the Foxglove live view, the URDF.

No rclpy here: :mod:`~mip_control.view.geometry` (the drawn robot, its frames),
:mod:`~mip_control.view.foxglove_view` (the WebSocket server and its channels),
:mod:`~mip_control.view.layout` (the Foxglove layout of the repository) and
:mod:`~mip_control.view.urdf`. The ROS glue is :mod:`mip_control.ros.view_node` and
:mod:`mip_control.ros.markers`; the animation is :mod:`mip_control.analysis.animate`.
"""
