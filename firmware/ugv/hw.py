"""Board hardware from a pin map: the one place that turns pin numbers into machine objects.

At boot ``main.py`` drives every motor input low straight from the pin map, before it
imports this module.  ``motors(board, cfg, pwm_factory, pin_factory)`` builds the
two ``motor.Motor`` drivers from the board's wiring tuples; the factories are
``machine.PWM(machine.Pin(n))`` / ``machine.Pin(n, Pin.OUT)`` on a real board and the
recording fakes of ``unixhw`` on the host.  ``build(board, cfg)`` returns
``(uart, left, right, wdt)`` for a real board (``machine`` imported only there).
"""

from motor import Motor


def make_motor(wiring, cfg, invert, pwm_factory, pin_factory):
    kind = wiring[0]
    kw = {
        "invert": invert,
        "freq_hz": cfg["pwm_hz"],
        "min_duty_e4": cfg["min_duty_e4"],
        "deadband_e4": cfg["deadband_e4"],
        "brake": cfg["brake"],
    }
    if kind == "2pwm":
        return Motor(pwm_factory(wiring[1]), b=pwm_factory(wiring[2]), **kw)
    if kind == "pwmdir":
        dir2 = wiring[3] if len(wiring) > 3 else None
        return Motor(pwm_factory(wiring[1]), dir_pin=pin_factory(wiring[2]),
                     dir2_pin=pin_factory(dir2) if dir2 is not None else None, **kw)
    raise ValueError("unknown motor wiring %r (use '2pwm' or 'pwmdir')" % (kind,))


def motors(board, cfg, pwm_factory, pin_factory):
    return (make_motor(board.LEFT, cfg, cfg["invert_left"], pwm_factory, pin_factory),
            make_motor(board.RIGHT, cfg, cfg["invert_right"], pwm_factory, pin_factory))


def build(board, cfg):
    """(uart, left, right, wdt) of a real MicroPython board."""
    from machine import PWM, UART, Pin

    def out_pin(n):
        return Pin(n, Pin.OUT, value=0)

    def pwm(n):
        return PWM(Pin(n))

    left, right = motors(board, cfg, pwm, out_pin)
    uart = UART(board.UART_ID, baudrate=cfg["baud"], tx=Pin(board.UART_TX), rx=Pin(board.UART_RX),
                timeout=0, rxbuf=256)
    wdt = None
    if cfg["wdt_ms"]:
        from machine import WDT

        wdt = WDT(timeout=cfg["wdt_ms"])
    return uart, left, right, wdt
