"""Print this board's HELLO frame over the REPL: how ``agc flash`` checks a fresh copy.

``identify.main()`` imports the firmware and protocol exactly as the boot does, encodes
the HELLO the board sends on its link at boot (with ``HS_KEYED`` when its link key loads), and
prints one line
``AGC-HELLO <hex of the frame> <sys.platform> <MicroPython version>``; the ground side
decodes it with its own protocol and compares the versions.
"""

import sys

import app
import keystore
from protocol import messages as pm
from protocol.codec import Encoder


def role():
    if sys.platform == "rp2":
        return pm.ROLE_PICO
    if sys.platform == "esp32":
        return pm.ROLE_ESP32
    return pm.ROLE_UNIX


def main():
    out = [0] * pm.MAX_FIELDS
    auth, why = keystore.load()
    app.hello_values(out, role(), pm.HS_KEYED if auth is not None else 0)
    if auth is not None:
        out[8] = auth.floor_s()
    enc = Encoder()
    n = enc.encode(pm.HELLO, out)
    hexs = "".join("%02x" % b for b in enc.buf[:n])
    v = sys.implementation.version
    print("AGC-HELLO %s %s %d.%d.%d" % (hexs, sys.platform, v[0], v[1], v[2]))
