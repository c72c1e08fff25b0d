"""Simulation and control of two-wheeled self-balancing robots: models, design, estimation,
the ROS 2 nodes and the ``mip`` command (the rooms: ``docs/layout.md``)."""
