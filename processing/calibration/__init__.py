"""Rig calibration: cameras, lens distortion, stereo, world poses, flat fields, colour.

``solve_calibration(archive)`` reads an archive's calibration frames,
``write_solution`` writes the calibration file (``calibration_file``), and
``check_calibration_matches`` refuses a calibration that belongs to another
rig, preset or image size. See ``docs/calibration.md``.
"""
