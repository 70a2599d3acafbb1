"""The rig contract of ``rig_msgs`` in Python, shared by everything that speaks it.

* :mod:`.qos`: topic and service names and the QoS profile of each, defined once;
* :mod:`.codes`: the message constants (purposes, kinds, results, states) by name;
* :mod:`.definitions`: the same read from ``.msg`` text (no ROS import), for record readers;
* :mod:`.convert`: samples x channels numpy arrays <-> ``rig_msgs`` messages;
* :mod:`.reports`: the ``rig_msgs/IterationReport`` builder.

``rig_sim`` (the emulated rig), ``ilc_drivefile``'s rig client, its campaign record and the
``runs`` tool all use these, so a change of the contract is made here and in ``rig_msgs``.
"""
