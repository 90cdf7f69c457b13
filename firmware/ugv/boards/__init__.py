"""Board pin maps: one module per board, holding its pins and nothing else.

Each board module defines ``NAME``, ``ROLE`` (``protocol.messages`` ``ROLE_*``), the link
UART (``UART_ID``, ``UART_TX``, ``UART_RX``), ``LED`` (or None), and per motor a wiring
``LEFT`` / ``RIGHT`` = ``("2pwm", pin_a, pin_b)`` or ``("pwmdir", pin_pwm, pin_dir,
pin_dir2 or None)``.  ``hw.py`` turns a pin map into machine objects.
"""
