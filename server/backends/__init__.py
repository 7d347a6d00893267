"""Backends of the Avatar: ``virtual`` (PyBullet) and ``dynamixel`` (real servos)."""
