"""Dynamics of a hermetic reciprocating compressor with flexible bearings.

After Kurka, Izuka & Paulino, "Dynamic loads of reciprocating compressors with flexible
bearings", Mech. Mach. Theory 52 (2012) 130-143. See docs/derivation.md.

Data flows one way: :mod:`parameters` -> :mod:`kinematics`, :mod:`bearings`, :mod:`gas`
-> :mod:`pinned`, :mod:`flexible` -> :mod:`stepping` -> :mod:`simulation`.
"""

__version__ = "0.1.0"
