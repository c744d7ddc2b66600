"""Simulated sensors of the wheelchair: spinning LiDAR (``lidar``) cast by ``raycast``, camera (``camera``),
visibility ground truth (``visibility``), the rig that captures one frame from a world (``rig``), the scenario
``[sensors]`` table (``config``) and pictures of the data (``draw``). Conventions: docs/sensors.md."""
