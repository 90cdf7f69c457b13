"""ESP32 DevKit (v1, 38 pins): XBee on UART2, a TB6612FNG (PWM + two direction inputs per motor).

GPIO17/16 = UART2 TX/RX to the XBee.  Left motor: PWMA = GPIO25, AIN1/AIN2 =
GPIO26/GPIO27; right motor: PWMB = GPIO32, BIN1/BIN2 = GPIO33/GPIO14.  STBY of the
TB6612 is tied high in hardware.  GPIO2 = on-board LED.  (GPIO 0/2/12/15 are boot
strapping pins; none drives a motor.)
"""

NAME = "esp32"
ROLE = 2  # protocol.messages.ROLE_ESP32
UART_ID = 2
UART_TX = 17
UART_RX = 16
LED = 2
LEFT = ("pwmdir", 25, 26, 27)
RIGHT = ("pwmdir", 32, 33, 14)
