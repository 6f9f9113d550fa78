"""Tile reconstruction: height, color and gloss maps of one tile on its regular world grid."""
