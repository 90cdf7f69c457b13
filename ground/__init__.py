"""agc ground station: the click CLI and everything the ground side of a session does.

Heavy dependencies (OpenCV, pymavlink, matplotlib) are imported by the modules that
need them, never here, so that ``agc --help`` and ``agc --version`` stay instant.
"""

__version__ = "0.1.0"
