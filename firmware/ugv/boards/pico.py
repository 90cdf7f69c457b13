"""Raspberry Pi Pico (RP2040), the default board: XBee on UART0, a DRV8833 (two PWM per motor).

GP0/GP1 = UART0 TX/RX to the XBee (DIN/DOUT).  GP2/GP3 drive the left motor's
AIN1/AIN2, GP6/GP7 the right motor's BIN1/BIN2 (each pair on different PWM slices'
channels A/B so the two inputs of one motor get independent duties).  GP25 = on-board LED.
"""

NAME = "pico"
ROLE = 1  # protocol.messages.ROLE_PICO
UART_ID = 0
UART_TX = 0
UART_RX = 1
LED = 25
LEFT = ("2pwm", 2, 3)
RIGHT = ("2pwm", 6, 7)
