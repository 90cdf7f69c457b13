"""The host board: the MicroPython unix port, its UART a pty, its motors reported as data.

The pin numbers are labels for the simulated outputs (``unixhw.py``), so the unix board
runs exactly the same driver code as the real boards (two PWM per motor, like the Pico).
"""

NAME = "unix"
ROLE = 3  # protocol.messages.ROLE_UNIX
UART_ID = 0
UART_TX = 0
UART_RX = 1
LED = None
LEFT = ("2pwm", 2, 3)
RIGHT = ("2pwm", 6, 7)
