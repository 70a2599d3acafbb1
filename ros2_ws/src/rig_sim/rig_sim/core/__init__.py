"""The ROS-free rig models: interface, suspension rig and its kernel, linear presets, registry.

Every model plays a drive (samples x drive channels, engineering units) and returns the
response (samples x response channels).

* :mod:`.base`: the model interface, block-wise playouts, the interlock trip;
* :mod:`.params`: the suspension rig's physical parameters and the kernel's parameter vector;
* :mod:`.kernel`: the C kernel (``suspension_kernel.c``), its loader and its pure-Python twin;
* :mod:`.suspension`: the physically based suspension rig (the default);
* :mod:`.linearise`: its small-signal model;
* :mod:`.published`: the linear presets (``linear``, ``published``);
* :mod:`.registry`: name -> model (``make_rig``, ``RIG_NAMES``, ``DEFAULT_RIG``).
"""
