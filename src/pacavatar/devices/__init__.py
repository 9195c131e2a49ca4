"""The hardware boundary: one folder per device kind.

Each kind has a small interface (``base.py``), a simulated implementation, the real driver, the
real driver's pure protocol codec (bytes <-> values, no I/O) and an emulator that speaks the exact
bytes, so that the real driver can be run against the simulated world (``transport.py``).
"""
