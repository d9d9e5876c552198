"""The MJCF models of the package's own robots (arm.xml, hexapod.xml), installed as package data."""
