"""Synthetic paintings (relief, gloss, albedo from real photographs) and simulated scans.

Everything is drawn in millimetres from a seed, so a painting is the same at
every pixel size. ``paintings.make_painting`` gives the ready-made ones
(sunflowers, astronaut, flat); ``simulate_scan.simulate_scan`` renders a whole
SIMULATED scan into archives with the ground truth beside them.
"""
