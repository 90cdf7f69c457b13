// An emulated Raspberry Pi Pico (rp2040js) with its USB REPL and UART0 on TCP sockets and
// the PWM slices of the motor pins reported from their registers.
//
//   node tools/rp2040/sim.mjs FIRMWARE.bin BOOTROM.bin REPL_PORT UART_PORT
//
// FIRMWARE.bin: MicroPython's rp2 port built for RPI_PICO (build-RPI_PICO/firmware.bin),
// written to flash at 0x10000000; BOOTROM.bin: the RP2040's B1 bootrom (16 KB).  Neither
// is in this repository.  The MicroPython REPL (USB CDC) is served on 127.0.0.1:REPL_PORT
// and UART0 (GP0 TX / GP1 RX, the XBee of firmware/ugv/boards/pico.py) on
// 127.0.0.1:UART_PORT, one client each: `mpremote connect socket://127.0.0.1:REPL_PORT`
// and agc's serial links open them as socket:// URLs.  Prints one line per change of the
// motor pins' PWM registers (firmware/ugv/boards/pico.py: GP2/GP3 slice 1 A/B, GP6/GP7
// slice 3 A/B):  PWM <cycles> <slice> <CSR> <DIV> <CC> <TOP>  (hex register values, read
// with the emulator's bus reads of PWM_BASE 0x40050000 + 0x14 * slice), and "READY" once
// both sockets listen.  rp2040js counts Cortex-M0+ instruction cycles (core.cycles) and
// runs the peripherals' timers from them; it does not model XIP flash cache misses or bus
// contention, so cycles are not those of silicon.  Used by tools/rp2040check.py.
import fs from "node:fs";
import net from "node:net";
import { Simulator, USBCDC } from "rp2040js";

const [firmware, bootrom, replPort, uartPort] = process.argv.slice(2);
if (!uartPort) {
  process.stderr.write("usage: node tools/rp2040/sim.mjs FIRMWARE.bin BOOTROM.bin REPL_PORT UART_PORT\n");
  process.exit(2);
}
const PWM_BASE = 0x40050000;
const SLICES = [1, 3];

const sim = new Simulator();
const mcu = sim.rp2040;
const rom = fs.readFileSync(bootrom);
mcu.loadBootrom(new Uint32Array(rom.buffer, rom.byteOffset, rom.length / 4));
mcu.flash.set(fs.readFileSync(firmware), 0);

function serve(port, onData) {
  const state = { sock: null };
  const server = net.createServer((sock) => {
    if (state.sock) state.sock.destroy();
    state.sock = sock;
    sock.setNoDelay(true);
    sock.on("data", onData);
    sock.on("close", () => { if (state.sock === sock) state.sock = null; });
    sock.on("error", () => {});
  });
  return new Promise((resolve) => server.listen(Number(port), "127.0.0.1", () => resolve(state)));
}

const cdc = new USBCDC(mcu.usbCtrl);
let connected = false;
const pendingToDevice = [];
const repl = await serve(replPort, (data) => {
  for (const b of data) {
    if (connected) cdc.sendSerialByte(b);
    else pendingToDevice.push(b);
  }
});
cdc.onDeviceConnected = () => {
  connected = true;
  for (const b of pendingToDevice.splice(0)) cdc.sendSerialByte(b);
};
cdc.onSerialData = (buf) => { if (repl.sock) repl.sock.write(Buffer.from(buf)); };

const uart = await serve(uartPort, (data) => { for (const b of data) mcu.uart[0].feedByte(b); });
mcu.uart[0].onByte = (b) => { if (uart.sock) uart.sock.write(Buffer.from([b])); };

const last = {};
setInterval(() => {
  for (const s of SLICES) {
    const base = PWM_BASE + 0x14 * s;
    const regs = [0x00, 0x04, 0x0c, 0x10].map((o) => mcu.readUint32(base + o) >>> 0);
    const key = regs.join(",");
    if (last[s] !== key) {
      last[s] = key;
      process.stdout.write(`PWM ${mcu.core.cycles} ${s} ${regs.map((r) => r.toString(16)).join(" ")}\n`);
    }
  }
}, 20);

process.stdout.write("READY\n");
mcu.core.PC = 0x10000000;
sim.execute();
