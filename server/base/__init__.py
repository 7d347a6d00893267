"""The wheeled base the arm stands on (the paper's Pioneer 3DX), issue 10.

* :mod:`server.base.drive` — the :class:`BaseDrive` interface (velocity, move, stop, read);
* :mod:`server.base.factory` — :func:`create_drive`, the drive the settings ask for;
* :mod:`server.base.virtual` — a kinematic base in PyBullet that carries the limb;
* :mod:`server.base.pioneer` — a Pioneer over P2OS/ARCOS on a serial port;
* :mod:`server.base.control` — the server's side: limits, the piste, faults, halts.
"""
