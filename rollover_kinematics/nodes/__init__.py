"""ROS 2 nodes of the streaming graph: thin adapters over the streaming core.

bag_player -> imu_conditioner -> kinematics_integrator -> bag_recorder
(`composed` runs conditioner + integrator in one process with a direct hand-off).
See `rollover_kinematics.nodes.common` for the QoS, end-of-stream and flow-control
protocol shared by all of them.
"""
