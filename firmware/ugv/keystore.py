"""The board's link key (``sign.key``) and its signing high-water mark (``sign.hw``) in flash.

``load(key_path, hw_path)`` returns ``(auth, error)``: ``auth`` is a
``protocol.sign.Auth`` whose floor is the persisted reserve (every timestamp the board
could have accepted before its reset is then too old to replay), or None when no key
file exists; ``error`` is a one-line reason when a file is unusable (the board then
refuses to drive rather than run unprotected or with its replay guard at 0).
``saver(hw_path)`` returns the ``App.persist`` callable: it writes the reserve as 12 hex
digits to a temporary file and renames it over ``sign.hw`` (a reset mid-write leaves the
old file whole), about once a minute while the board is driven signed (see
``protocol/sign.py``), so the flash is not worn out.  ``agc flash --key FILE`` writes
``sign.key`` (64 hex digits, as ``agc keygen`` makes them).
"""

import os

from protocol import sign

KEY_FILE = "sign.key"
HW_FILE = "sign.hw"


def _read(path):
    try:
        f = open(path)
    except OSError:
        return None
    try:
        return f.read()
    finally:
        f.close()


def load(key_path=KEY_FILE, hw_path=HW_FILE):
    text = _read(key_path)
    if text is None:
        return None, None
    try:
        key = sign.parse_key(text)
    except ValueError as exc:
        return None, "%s: %s" % (key_path, exc)
    floor = 0
    hw = _read(hw_path)
    if hw is not None:
        hw = hw.strip()
        try:
            floor = int(hw, 16)
        except ValueError:
            return None, "%s holds %r, not a hex timestamp: delete it only with a new key" % (hw_path, hw[:20])
    return sign.Auth(key, floor), None


def saver(hw_path=HW_FILE):
    def save(ts):
        tmp = hw_path + ".tmp"
        f = open(tmp, "w")
        try:
            f.write("%012x\n" % ts)
        finally:
            f.close()
        os.rename(tmp, hw_path)

    return save
