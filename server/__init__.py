"""The Avatar: a REST/WebSocket server that embodies the brain in PyBullet or Dynamixel servos.

It never imports ``brain``; what both sides share lives in ``protocol``.
"""
