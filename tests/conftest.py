"""Shared pytest setup: the firmware's flat module layout on sys.path.

On the board the firmware's files sit at the filesystem root and import each other
flat (``import law``); the tests reproduce that by putting ``firmware/ugv`` on the
path, after the repository root (for ``protocol``).
"""

import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
for p in (ROOT, ROOT / "firmware" / "ugv"):
    if str(p) not in sys.path:
        sys.path.insert(0 if p == ROOT else len(sys.path), str(p))

