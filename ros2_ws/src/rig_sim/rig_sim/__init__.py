"""Emulated servo-hydraulic rig controller: rig models, the playout controller, the ROS node.

``rig_sim.core`` (the models) and ``rig_sim.playout`` (the controller's state machine) are
ROS-free; ``rig_sim.node`` is the ROS 2 node ``rig_sim``.
"""
__version__ = "0.2.0"
