"""Hardware behind small typed interfaces, each with a simulated twin.

``interfaces`` holds the Protocols the scan runner depends on; ``sim_*`` the
SIMULATED cameras (rendered by the virtual rig) and projector; ``gphoto2_camera``
and ``kmsdrm_projector`` the real ones (optional extras ``camera`` and ``projector``).
The controller itself is ``edge.device.DeviceClient`` over a serial port or the
twin's pty.
"""
