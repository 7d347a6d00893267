"""The wheeled base the arm stands on (the paper's Pioneer 3DX), issue 10.

* :mod:`server.base.drive` — the :class:`BaseDrive` interface (velocity, move, stop, read) and
  :func:`create_drive`;
* :mod:`server.base.virtual` — a kinematic base in PyBullet that carries the limb;
* :mod:`server.base.pioneer` — a Pioneer over P2OS/ARCOS on a serial port;
* :mod:`server.base.control` — the server's side: limits, the piste, faults, halts.
"""
