"""Data files shipped with ilc_drivefile (read with importlib.resources): default_target.rsp, full_vehicle_target.rsp."""
