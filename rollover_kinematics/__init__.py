"""Vehicle kinematics in rollover crash tests (Hu, Neal-Sturgess and Hassan 2006).

`core` holds the numerics (pure numpy/scipy, no ROS); `io` reads and writes bags and
parameter files; `sim` makes test data with known truth; `nodes` are thin rclpy adapters.
"""
__version__ = '0.1.0'
