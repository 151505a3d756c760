"""Numerical core: no ROS import, shared by the batch command, the nodes and the tests."""
