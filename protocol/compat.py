"""The one shim that lets protocol/ and firmware/ run on CPython and MicroPython alike.

MicroPython's compiler folds ``const()`` only when it is imported literally from
``micropython``, so modules write

    try:
        from micropython import const
    except ImportError:
        from protocol.compat import const

and get compile-time constants on the board and a plain identity on CPython.
"""

try:
    from micropython import const  # noqa: F401  # pyright: ignore[reportAssignmentType]
except ImportError:  # CPython
    def const(x):
        """Identity: on CPython a constant is just its value."""
        return x

try:
    import micropython  # noqa: F401

    IS_MICROPYTHON = True
except ImportError:
    IS_MICROPYTHON = False
