// Runs one MicroPython program on the WebAssembly port from npm, headless under node.
//
//   node tools/mpywasm.mjs PACKAGE/micropython.mjs HEAPSIZE TREE MOUNT PROGRAM.py
//
// Copies the folder TREE (e.g. the .mpy files tools/mpytest.py staged) into the port's
// in-memory file system at MOUNT, makes /scratch the current directory (a writable,
// empty flash, as a board has) and runs PROGRAM.py.  HEAPSIZE is the starting heap
// ("128K", "1M"); this port (the PyScript variant) grows its heap on demand and collects
// only between top-level calls (ports/webassembly/main.c), so the heap is not a bound.
// Output: the program's stdout and stderr; exit status 0 when the program ran to its
// end, 1 when it raised (the traceback on stderr).  Used by tools/mpytest.py --port wasm.
import fs from "node:fs";
import path from "node:path";
import { pathToFileURL } from "node:url";

const [pkg, heap, tree, mount, program] = process.argv.slice(2);
if (!program) {
  process.stderr.write("usage: node tools/mpywasm.mjs PACKAGE/micropython.mjs HEAPSIZE TREE MOUNT PROGRAM.py\n");
  process.exit(2);
}
const m = /^(\d+)([kKmM]?)$/.exec(heap);
if (!m) {
  process.stderr.write(`mpywasm: heap size ${heap} is not a number with an optional K or M\n`);
  process.exit(2);
}
const heapBytes = Number(m[1]) * ({ "": 1, k: 1024, m: 1048576 })[m[2].toLowerCase()];

const { loadMicroPython } = await import(pathToFileURL(pkg).href);
const mp = await loadMicroPython({
  heapsize: heapBytes,
  stdout: (line) => process.stdout.write(line + "\n"),
  stderr: (line) => process.stderr.write(line + "\n"),
});

function copyInto(src, dest) {
  mp.FS.mkdirTree(dest);
  for (const ent of fs.readdirSync(src, { withFileTypes: true })) {
    const s = path.join(src, ent.name);
    const d = dest + "/" + ent.name;
    if (ent.isDirectory()) copyInto(s, d);
    else mp.FS.writeFile(d, fs.readFileSync(s));
  }
}
copyInto(tree, mount);
mp.FS.mkdirTree("/scratch");

try {
  mp.runPython("import os\nos.chdir('/scratch')\n");
  mp.runPython(fs.readFileSync(program, "utf8"));
} catch (err) {
  process.stderr.write(String(err && err.message ? err.message : err) + "\n");
  process.exitCode = 1;
}
