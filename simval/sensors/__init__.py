"""Simulated sensors of the wheelchair: spinning LiDAR (``lidar``), camera (``camera``), visibility ground truth
(``visibility``) and the rig that captures one frame from a world (``rig``)."""
