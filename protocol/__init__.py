"""agc's versioned binary radio protocol, shared by the ground station and the UGV firmware.

Pure bytes in, bytes out; the same source runs on CPython and MicroPython.  The
specification, with byte layouts and test vectors, is ``protocol/SPEC.md``.
"""
